// Shared by the renderer pages: a fixed square canvas, a render loop, and helpers the driver calls.
//
// Each page sets `window.splatViewer = makeViewer({...})` with four renderer-specific functions:
//   load(url, kind) -> info   (kind: "ply" | "glb"; info: what the renderer built)
//   unload()                  remove what load added
//   setTime(t)                pose the loaded animation at t seconds (no-op without one)
//   renderOnce()              draw one frame
// Frames are drawn on demand: waitFrames(n) draws n (one per animation frame).

export const SIZE = Number(new URLSearchParams(location.search).get("size") || 256);

export function makeCanvas() {
  const canvas = document.createElement("canvas");
  canvas.width = SIZE;
  canvas.height = SIZE;
  canvas.style.width = `${SIZE}px`;
  canvas.style.height = `${SIZE}px`;
  canvas.style.display = "block";
  document.body.style.margin = "0";
  document.body.style.background = "#000";
  document.body.appendChild(canvas);
  return canvas;
}

// The camera every page uses, in a right-handed +Y-up world (glTF's): at +Z looking at the origin.
export const CAMERA = { position: [0, 0, 3.2], target: [0, 0, 0], fovDeg: 40, near: 0.05, far: 100 };

export function makeViewer(impl) {
  // Frames are drawn on demand (waitFrames), not continuously: SwiftShader is slow, and a frame drawn
  // while the driver takes a screenshot is time lost. Asynchronous work (sort workers, shader
  // compiles) goes on between frames; the driver retakes a shot until two in a row agree.
  let frames = 0;
  let owed = 0;
  let waiters = [];
  const errors = [];
  const frameMs = [];
  window.addEventListener("error", (e) => errors.push(String(e.message || e)));
  window.addEventListener("unhandledrejection", (e) => errors.push(String(e.reason && e.reason.stack || e.reason)));
  const tick = () => {
    if (owed <= 0) return;
    try {
      const t0 = performance.now();
      impl.renderOnce();
      frameMs.push(performance.now() - t0);
    } catch (e) {
      errors.push(String(e && e.stack || e));
    }
    frames++;
    owed--;
    if (owed > 0) requestAnimationFrame(tick);
    else {
      const done = waiters;
      waiters = [];
      for (const w of done) w(frames);
    }
  };
  const waitFrames = (n) => new Promise((resolve) => {
    waiters.push(resolve);
    const idle = owed <= 0;
    owed = Math.max(owed, n);
    if (idle) requestAnimationFrame(tick);
  });
  return {
    renderer: impl.name,
    version: impl.version,
    errors,
    frameMs,
    waitFrames,
    async load(url, kind) {
      const info = await impl.load(url, kind);
      await waitFrames(3);
      return info;
    },
    async unload() {
      await impl.unload();
      await waitFrames(3);
    },
    async setTime(t) {
      await impl.setTime(t);
      await waitFrames(3);
    },
  };
}

// Decode a PNG (a screenshot the driver took) to RGBA bytes, base64: the driver stores them raw.
window.decodePng = async (b64) => {
  const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
  const bitmap = await createImageBitmap(new Blob([bytes], { type: "image/png" }));
  const c = new OffscreenCanvas(bitmap.width, bitmap.height);
  const ctx = c.getContext("2d");
  ctx.drawImage(bitmap, 0, 0);
  const data = ctx.getImageData(0, 0, bitmap.width, bitmap.height).data;
  let s = "";
  for (let i = 0; i < data.length; i += 0x8000) s += String.fromCharCode.apply(null, data.subarray(i, i + 0x8000));
  return { width: bitmap.width, height: bitmap.height, rgba: btoa(s) };
};
