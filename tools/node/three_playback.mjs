// Load a glTF/GLB with three.js's GLTFLoader in Node, play its first animation with an
// AnimationMixer, and report what three built and where every visible point ends up.
//
//   node tools/node/three_playback.mjs FILE.glb [--times 0,0.5,...] [--out POS.f32]
//        [--expect EXPECTED.f32] [--loop] [--splat-plugin]
//
// Prints one JSON object: the objects three created (Points / Mesh / ...), their attributes and
// morph attributes, the animation clips and their tracks, and for each sample time the morph
// influences, which renderables are visible (world scale ≠ 0) and, for the visible ones, the
// world position of every point computed as three's vertex shader does it
// (position · baseInfluence + Σ influence_i · morphPosition_i, baseInfluence = 1 when
// morphTargetsRelative, else 1 − Σ influences; then the object's matrixWorld).
// --out writes those positions as raw little-endian float32 [S, M, 3] (M: visible points, the
// same at every sample); --expect reads such a file and reports maxAbsDiff per sample.
// By default the clip plays once and clamps at its end (so t = duration shows the last key);
// --loop keeps three's default LoopRepeat, which wraps t = duration back to 0.
// --splat-plugin registers three's own GLTFGaussianSplatLoaderExtension (WebGPU objects).
import { readFile, writeFile } from "node:fs/promises";
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

function parseArgs(argv) {
  const args = { file: null, times: [], out: null, expect: null, loop: false, plugin: false };
  for (let i = 0; i < argv.length; i++) {
    const a = argv[i];
    if (a === "--times") args.times = argv[++i].split(",").filter((s) => s !== "").map(Number);
    else if (a === "--out") args.out = argv[++i];
    else if (a === "--expect") args.expect = argv[++i];
    else if (a === "--loop") args.loop = true;
    else if (a === "--splat-plugin") args.plugin = true;
    else if (args.file === null) args.file = a;
    else throw new Error(`unexpected argument ${a}`);
  }
  if (args.file === null) throw new Error("usage: three_playback.mjs FILE [--times t,...] [--out f] [--expect f]");
  return args;
}

const INTERPOLATION = { [THREE.InterpolateDiscrete]: "DISCRETE", [THREE.InterpolateLinear]: "LINEAR",
  [THREE.InterpolateSmooth]: "SMOOTH" };

const warnings = [];
console.warn = (...parts) => warnings.push(parts.map(String).join(" "));

const args = parseArgs(process.argv.slice(2));
const bytes = await readFile(args.file);
const data = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength);
const loader = new GLTFLoader();
if (args.plugin) {
  const { GLTFGaussianSplatLoaderExtension } = await import("three/addons/loaders/GLTFGaussianSplatLoaderExtension.js");
  loader.register((parser) => new GLTFGaussianSplatLoaderExtension(parser));
}
const gltf = await new Promise((resolve, reject) => loader.parse(data, "", resolve, reject));
const scene = gltf.scene;
scene.updateMatrixWorld(true);

const typeCounts = {};
const renderables = [];
scene.traverse((o) => {
  typeCounts[o.type] = (typeCounts[o.type] || 0) + 1;
  if (o.geometry !== undefined) renderables.push(o);
});

function describe(o) {
  const g = o.geometry;
  const attributes = {};
  for (const [name, a] of Object.entries(g.attributes)) {
    attributes[name] = { itemSize: a.itemSize, count: a.count, normalized: a.normalized,
      array: a.array ? a.array.constructor.name : null };
  }
  const morph = {};
  for (const [name, list] of Object.entries(g.morphAttributes)) morph[name] = list.length;
  const m = Array.isArray(o.material) ? o.material[0] : o.material;
  return {
    name: o.name, type: o.type, isPoints: o.isPoints === true, isMesh: o.isMesh === true,
    count: centres(o) ? centres(o).count : null,
    attributes, morphAttributes: morph, morphTargetsRelative: g.morphTargetsRelative,
    morphTargetInfluences: o.morphTargetInfluences ? o.morphTargetInfluences.length : 0,
    material: m ? { type: m.type, vertexColors: m.vertexColors, size: m.size, sizeAttenuation: m.sizeAttenuation,
      transparent: m.transparent } : null,
    boundingSphere: g.boundingSphere ? { center: g.boundingSphere.center.toArray(), radius: g.boundingSphere.radius }
      : null,
  };
}

const clips = gltf.animations.map((c) => ({
  name: c.name, duration: c.duration,
  tracks: c.tracks.map((t) => ({ name: t.name, valueType: t.ValueTypeName, keys: t.times.length,
    valueSize: t.getValueSize(), interpolation: INTERPOLATION[t.getInterpolation()] ?? t.getInterpolation(),
    firstTime: t.times[0], lastTime: t.times[t.times.length - 1] })),
}));

// The splat centres: GaussianSplat (--splat-plugin) keeps them in a private attribute and gives its
// geometry a quad instead; everything else uses geometry.attributes.position.
const centres = (o) => o._positionAttribute ?? o.geometry.attributes.position;

// Object-space position of vertex i as three's morphtarget_vertex chunk computes it.
function morphedLocal(o, i, out) {
  const g = o.geometry;
  const pos = centres(o);
  out.set(pos.getX(i), pos.getY(i), pos.getZ(i));
  const targets = g.morphAttributes.position;
  const w = o.morphTargetInfluences;
  if (targets === undefined || w === undefined) return out;
  let sum = 0;
  for (const v of w) sum += v;
  out.multiplyScalar(g.morphTargetsRelative ? 1 : 1 - sum);
  for (let j = 0; j < targets.length; j++) {
    if (w[j] !== 0) {
      out.x += targets[j].getX(i) * w[j];
      out.y += targets[j].getY(i) * w[j];
      out.z += targets[j].getZ(i) * w[j];
    }
  }
  return out;
}

let expected = null;
if (args.expect !== null) {
  const e = await readFile(args.expect);
  expected = new Float32Array(e.buffer.slice(e.byteOffset, e.byteOffset + e.byteLength));
}

const mixer = new THREE.AnimationMixer(scene);
let action = null;
if (gltf.animations.length > 0) {
  action = mixer.clipAction(gltf.animations[0]);
  if (!args.loop) {
    action.setLoop(THREE.LoopOnce);
    action.clampWhenFinished = true;
  }
  action.play();
}

const samples = [];
const chunks = [];
let offset = 0;
const v = new THREE.Vector3();
const ref = new THREE.Vector3();
const scaleV = new THREE.Vector3();
const sphere = new THREE.Sphere();
for (const t of args.times) {
  // A LoopOnce action that reached its end is paused; reset it so every sample starts fresh.
  if (action !== null) action.reset().play();
  mixer.setTime(t);
  scene.updateMatrixWorld(true);
  const visible = [];
  const points = [];
  let maxVsThreeCPU = 0;
  let outsideBounds = 0;
  let hiddenPoints = 0;
  const hiddenSpots = new Set();
  const influences = {};
  for (const o of renderables) {
    if (o.morphTargetInfluences) influences[o.name] = Array.from(o.morphTargetInfluences);
    // Column lengths of matrixWorld (getWorldScale/decompose report 1 for a singular matrix).
    const cols = [0, 1, 2].map((c) => scaleV.setFromMatrixColumn(o.matrixWorld, c).length());
    const n = centres(o).count;
    if (!o.visible || cols.some((c) => c === 0)) {
      // A zero-scale node still draws: all of its points land on its world origin.
      hiddenPoints += n;
      for (let i = 0; i < n; i++) {
        morphedLocal(o, i, v).applyMatrix4(o.matrixWorld);
        hiddenSpots.add(v.toArray().join(","));
      }
      continue;
    }
    visible.push(o.name);
    if (o.geometry.boundingSphere) sphere.copy(o.geometry.boundingSphere).applyMatrix4(o.matrixWorld);
    for (let i = 0; i < n; i++) {
      morphedLocal(o, i, v).applyMatrix4(o.matrixWorld);
      points.push(v.x, v.y, v.z);
      if (o.geometry.boundingSphere && v.distanceTo(sphere.center) > sphere.radius * (1 + 1e-6) + 1e-6) outsideBounds++;
      if (o._positionAttribute === undefined) {  // three's own CPU morph (Mesh.getVertexPosition) as a cross-check
        THREE.Mesh.prototype.getVertexPosition.call(o, i, ref).applyMatrix4(o.matrixWorld);
        maxVsThreeCPU = Math.max(maxVsThreeCPU, ref.distanceTo(v));
      }
    }
  }
  const rec = { t, visible, count: points.length / 3, influences, maxDiffVsThreeGetVertexPosition: maxVsThreeCPU,
    pointsOutsideBoundingSphere: outsideBounds, hiddenPoints, hiddenDistinctPositions: hiddenSpots.size };
  if (expected !== null) {
    let m = 0;
    for (let i = 0; i < points.length; i++) {
      const e = expected[offset + i];
      m = Math.max(m, e === undefined ? Infinity : Math.abs(points[i] - e));
    }
    rec.maxAbsDiff = m;
  }
  offset += points.length;
  chunks.push(Float32Array.from(points));
  samples.push(rec);
}
if (args.out !== null) {
  const all = new Float32Array(offset);
  let o = 0;
  for (const c of chunks) { all.set(c, o); o += c.length; }
  await writeFile(args.out, Buffer.from(all.buffer));
}
if (expected !== null && expected.length !== offset) warnings.push(`expected has ${expected.length} floats, got ${offset}`);

process.stdout.write(JSON.stringify({
  three: THREE.REVISION, objects: typeCounts, renderables: renderables.map(describe), clips, samples, warnings,
}));
