// Open splat files in real web splat renderers in headless Chromium and take screenshots.
//
//   node tools/web/render_splats.mjs JOBS.json OUT_DIR
//
// JOBS.json: {"data_dir": DIR, "size": 256, "jobs": [{"id": "three-flipbook", "renderer": "three",
//             "file": "figure.glb", "kind": "glb", "times": [0, 0.5]}, ...]}
//   renderer: a page under tools/web/pages/ (three | babylon | spark); kind: "glb" or "ply";
//   times: seconds to pose the animation at (a static file: [0]).
//
// A node HTTP server on 127.0.0.1 (a free port) serves /pages/ (tools/web/pages), /node_modules/
// (tools/node/node_modules: import maps point there, nothing comes from a CDN) and /data/ (DIR).
// Chromium is Debian's (/usr/bin/chromium, or $CHROMIUM), driven by playwright-core, with WebGL2 on
// SwiftShader and a fresh profile folder; every request to any other host is aborted and listed.
// For each job: a background-only screenshot (nothing loaded), then one per time. A screenshot is
// retaken until two in a row are identical (asynchronous sorters settle). OUT_DIR gets
// <id>_<label>.png, <id>_<label>.rgba (raw RGBA8, size × size) and report.json.
import { createServer } from "node:http";
import { createRequire } from "node:module";
import { mkdtempSync, readFileSync, rmSync, writeFileSync, mkdirSync, createReadStream, statSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, extname, join, normalize, resolve, sep } from "node:path";
import { fileURLToPath } from "node:url";

const HERE = dirname(fileURLToPath(import.meta.url));
const NODE_DIR = resolve(HERE, "..", "node");
const require = createRequire(join(NODE_DIR, "package.json"));
const { chromium } = require("playwright-core");

const FLAGS = ["--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
  "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
  "--disable-sync"];
const TYPES = { ".html": "text/html", ".js": "text/javascript", ".mjs": "text/javascript", ".json": "application/json",
  ".wasm": "application/wasm", ".glb": "model/gltf-binary", ".gltf": "model/gltf+json", ".ply": "application/octet-stream",
  ".map": "application/json" };

const LOAD_TIMEOUT_MS = 60000;
const [jobsPath, outDir] = process.argv.slice(2);
if (!jobsPath || !outDir) throw new Error("usage: render_splats.mjs JOBS.json OUT_DIR");
const spec = JSON.parse(readFileSync(jobsPath, "utf8"));
const size = spec.size ?? 256;
mkdirSync(outDir, { recursive: true });

const roots = { "/pages/": join(HERE, "pages"), "/node_modules/": join(NODE_DIR, "node_modules"),
  "/data/": resolve(spec.data_dir) };

function serve(req, res) {
  const path = decodeURIComponent(new URL(req.url, "http://127.0.0.1").pathname);
  for (const [prefix, dir] of Object.entries(roots)) {
    if (!path.startsWith(prefix)) continue;
    const file = normalize(join(dir, path.slice(prefix.length)));
    if (file !== dir && !file.startsWith(dir + sep)) break;
    let st;
    try { st = statSync(file); } catch { break; }
    if (!st.isFile()) break;
    res.writeHead(200, { "Content-Type": TYPES[extname(file)] ?? "application/octet-stream", "Content-Length": st.size,
      "Cache-Control": "no-store" });
    createReadStream(file).pipe(res);
    return;
  }
  res.writeHead(404, { "Content-Type": "text/plain" });
  res.end("not found");
}

const server = createServer(serve);
await new Promise((ok) => server.listen(0, "127.0.0.1", ok));
const origin = `http://127.0.0.1:${server.address().port}`;

const T0 = Date.now();
const log = (msg) => {
  if (process.env.RENDER_SPLATS_VERBOSE) process.stderr.write(`[${((Date.now() - T0) / 1000).toFixed(1)}s] ${msg}\n`);
};
const profile = mkdtempSync(join(tmpdir(), "animus3d-chromium-"));
const report = { browser: null, renderers: {}, jobs: [] };
const external = [];
let context = null;
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium", headless: true, args: FLAGS,
    viewport: { width: size, height: size }, deviceScaleFactor: 1,
  });
  report.browser = context.browser()?.version() ?? null;
  await context.route("**/*", (route) => {
    const url = route.request().url();
    if (url.startsWith(origin + "/") || url.startsWith("data:") || url.startsWith("blob:")) return route.continue();
    external.push(url);
    return route.abort();
  });

  const byRenderer = new Map();
  for (const job of spec.jobs) {
    if (!byRenderer.has(job.renderer)) byRenderer.set(job.renderer, []);
    byRenderer.get(job.renderer).push(job);
  }

  for (const [name, jobs] of byRenderer) {
    log(`open ${name}`);
    const page = await context.newPage();
    const console_ = [];
    page.on("console", (m) => { if (m.type() === "error" || m.type() === "warning") console_.push(`${m.type()}: ${m.text()}`); });
    page.on("pageerror", (e) => console_.push(`pageerror: ${e.message}`));
    const t0 = Date.now();
    await page.goto(`${origin}/pages/${name}.html?size=${size}`);
    await page.waitForFunction(() => window.viewerReady === true, null, { timeout: 60000 });
    const meta = await page.evaluate(() => ({ renderer: window.splatViewer.renderer, version: String(window.splatViewer.version),
      gl: (() => { const gl = document.createElement("canvas").getContext("webgl2");
        const d = gl && gl.getExtension("WEBGL_debug_renderer_info");
        return d ? gl.getParameter(d.UNMASKED_RENDERER_WEBGL) : null; })() }));
    report.renderers[name] = { ...meta, pageLoadMs: Date.now() - t0 };

    // Retake until two shots in a row agree and, with a file loaded, differ from the background shot
    // (a renderer still sorting or compiling draws nothing yet).
    const shoot = async (id, label, background = null) => {
      let prev = null;
      let png = null;
      let tries = 0;
      for (; tries < 12; tries++) {
        await page.evaluate(() => window.splatViewer.waitFrames(3));
        png = await page.screenshot({ clip: { x: 0, y: 0, width: size, height: size }, type: "png" });
        if (prev !== null && png.equals(prev) && (background === null || !png.equals(background))) break;
        prev = png;
      }
      const { width, height, rgba } = await page.evaluate((b64) => window.decodePng(b64), png.toString("base64"));
      const base = `${id}_${label}`;
      writeFileSync(join(outDir, `${base}.png`), png);
      writeFileSync(join(outDir, `${base}.rgba`), Buffer.from(rgba, "base64"));
      return { label, png: `${base}.png`, rgba: `${base}.rgba`, width, height, stable: tries < 12, tries: tries + 1,
        bytes: png };
    };

    for (const job of jobs) {
      const rec = { ...job, info: null, error: null, shots: [], console: [] };
      const start = console_.length;
      const t1 = Date.now();
      try {
        await page.evaluate(() => window.splatViewer.unload());
        const bg = await shoot(job.id, "background");
        rec.shots.push(bg);
        const loading = page.evaluate(({ url, kind }) => window.splatViewer.load(url, kind),
          { url: `${origin}/data/${job.file}`, kind: job.kind });
        let timer;
        const timeout = new Promise((_, reject) => {
          timer = setTimeout(() => reject(new Error(`load timed out after ${LOAD_TIMEOUT_MS} ms`)), LOAD_TIMEOUT_MS);
        });
        try {
          rec.info = await Promise.race([loading, timeout]);
        } finally {
          clearTimeout(timer);
        }
        for (const t of job.times ?? [0]) {
          await page.evaluate((tt) => window.splatViewer.setTime(tt), t);
          rec.shots.push({ t, ...(await shoot(job.id, `t${t.toFixed(3)}`, bg.bytes)) });
        }
      } catch (e) {
        rec.error = String(e && e.message || e);
      }
      for (const shot of rec.shots) delete shot.bytes;
      try {
        rec.frameMs = await page.evaluate(() => window.splatViewer.frameMs.splice(0).map(Math.round));
        rec.pageErrors = await page.evaluate(() => window.splatViewer.errors.splice(0));
      } catch (e) {
        rec.pageErrors = [`the page did not answer: ${e && e.message || e}`];
      }
      rec.console = console_.slice(start);
      rec.ms = Date.now() - t1;
      report.jobs.push(rec);
      log(`${job.id}: ${rec.ms} ms${rec.error ? ` (${rec.error})` : ""}`);
    }
    await page.close();
    log(`closed ${name}`);
  }
} finally {
  report.externalRequests = external;
  writeFileSync(join(outDir, "report.json"), JSON.stringify(report, null, 1));
  log("closing");
  if (context !== null) await context.close();
  log("closed");
  server.closeAllConnections();
  server.close();
  rmSync(profile, { recursive: true, force: true });
}
process.stdout.write(JSON.stringify({ ok: true, report: join(outDir, "report.json") }) + "\n");
