"""Import splat files into real Blender (``bpy``) and report what Blender makes of them, as JSON.

Run with a Python that has Blender as a module (PyPI ``bpy`` 4.5.x needs CPython 3.11, ``bpy``
5.3.x CPython 3.13), not with the animus3d environment (this script imports only ``bpy`` and
``numpy``)::

    python3.11 -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy==4.5.15
    python3.13 -m venv /tmp/bpy53 && /tmp/bpy53/bin/pip install bpy==5.3.1
    /tmp/bpyenv/bin/python tools/blender/check_blender_import.py walk.usdc walk.glb walk.ply walk_seq/ \
        [--expect walk.expected.npz] [--frames 0:7] [--dump-dir DIR]

For every file the scene is reset to Blender's empty factory settings, the file is imported with
the default options of ``bpy.ops.wm.usd_import``, ``bpy.ops.import_scene.gltf`` or
``bpy.ops.wm.ply_import`` (a folder: all its ``.ply`` files in one call, as when they are all
selected in the file browser; Blender has no importer for a PLY sequence), and the report
lists the operator result, the lines Blender printed while importing (warnings included), the
scene's fps and frame range, every object that was created (type, parent, point count, modifiers,
shape keys, animation curves, attributes; a point cloud's ``pointcloud_type``, which Blender 5.3
sets to ``GAUSSIAN_SPLAT`` for splats) and, for every integer frame of the animated range, the
objects that are displayed (non-degenerate world matrix) with their world-space point count and
centroid.

``--expect`` names an ``.npz`` with ``times`` ``[T]`` (seconds), ``positions`` ``[T, N, 3]``
(world space, Blender's Z-up frame: x right, y forward, z up), ``fps`` (the asset's frame rate) and
optionally ``time_codes_per_second`` (of the USD files; default ``fps``). Frame k is then looked up
at the Blender frame where the importer puts time ``times[k]`` (USD: the time code
``times[k]·time_codes_per_second``, as Blender maps USD time codes 1:1 to frames; glTF:
``times[k]`` × the scene's fps; PLY, which has no time, likewise) — a sub-frame when that is not
an integer — and the displayed points are compared index by index with ``positions[k]``.
Optional ``colors`` ``[N, 3]`` (linear), ``radii`` ``[N]`` (the fallback's σ̄) and ``opacities``
``[N]`` are compared with the displayed objects' point attributes at the first frame, and ``quats``
``[N, 4]`` (w, x, y, z, in the same world frame) with ``scales`` ``[N, 3]`` (σ) with the splats'
world covariances R·diag(σ²)·Rᵀ, from the ``rotation`` and ``scale`` attributes that Blender 5.3
gives splats (relative to the largest expected entry).

``--frames=A:B`` overrides the sampled range (write it with ``=`` when A is negative).
``--render DIR`` also renders the first sampled frame with Cycles (CPU, 96×96, one sample) and
reports the fraction of covered pixels: a point cloud renders as spheres, loose mesh vertices
render nothing. ``--dump-dir`` writes the per-frame world positions of
each file as ``<dir>/<file name>.blender.npz`` (``frames`` [F], ``positions`` [F, M, 3]; M may vary,
so frames are stored as ``p<frame>``).

The JSON report goes to stdout; everything Blender prints is captured into the report.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import bpy
import numpy as np

USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
GLTF_SUFFIXES = (".glb", ".gltf")
PLY_SUFFIXES = (".ply",)
DEGENERATE_DET = 1e-12
"""A world matrix whose |det| is below this collapses the object to a point (flipbook: hidden)."""


@contextmanager
def captured_output(lines: list[str]) -> Iterator[None]:
    """Redirect file descriptors 1 and 2 (C and Python output) into ``lines`` for the duration."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 1)
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            lines.extend(line for line in sink.read().decode("utf-8", "replace").splitlines() if line.strip())


def import_file(path: Path) -> Any:
    """Run Blender's importer for ``path`` with its default options; returns the operator result.

    A folder imports all its ``.ply`` files at once (the PLY importer's multi-file selection)."""
    if path.is_dir():
        names = sorted(p.name for p in path.iterdir() if p.suffix.lower() in PLY_SUFFIXES)
        return bpy.ops.wm.ply_import(directory=str(path), files=[{"name": n} for n in names])
    suffix = path.suffix.lower()
    if suffix in USD_SUFFIXES:
        return bpy.ops.wm.usd_import(filepath=str(path))
    if suffix in GLTF_SUFFIXES:
        return bpy.ops.import_scene.gltf(filepath=str(path))
    if suffix in PLY_SUFFIXES:
        return bpy.ops.wm.ply_import(filepath=str(path))
    raise SystemExit(f"{path}: not a USD, glTF or PLY file or a folder of PLYs (suffix {suffix!r})")


def importer_name(path: Path) -> str:
    """``usd``, ``gltf`` or ``ply`` (a folder of PLYs too): which importer ``import_file`` runs."""
    suffix = "" if path.is_dir() else path.suffix.lower()
    if suffix in USD_SUFFIXES:
        return "usd"
    return "gltf" if suffix in GLTF_SUFFIXES else "ply"


def _fcurves(anim: Any) -> list[Any]:
    """The F-curves of the action slot an ID uses: through the layered-action channelbag
    (Blender ≥ 4.4), else the legacy ``action.fcurves`` list."""
    action, slot = anim.action, getattr(anim, "action_slot", None)
    if slot is not None and getattr(action, "layers", None):
        for layer in action.layers:
            for strip in layer.strips:
                bag = strip.channelbag(slot)
                if bag is not None:
                    return list(bag.fcurves)
        return []
    return list(action.fcurves)


def _action_curves(id_data: Any) -> list[dict[str, Any]]:
    """The animation curves of an ID (object or shape keys): data path, key frames, interpolation."""
    anim = getattr(id_data, "animation_data", None)
    if anim is None or anim.action is None:
        return []
    curves = []
    for fc in _fcurves(anim):
        keys = list(fc.keyframe_points)
        curves.append(
            {
                "data_path": fc.data_path,
                "index": fc.array_index,
                "key_frames": [round(k.co[0], 6) for k in keys],
                "interpolation": sorted({k.interpolation for k in keys}),
            }
        )
    return curves


def describe_object(obj: Any) -> dict[str, Any]:
    """What Blender created for one object (at the current frame)."""
    data = obj.data
    info: dict[str, Any] = {
        "name": obj.name,
        "type": obj.type,
        "parent": obj.parent.name if obj.parent else None,
        "data": type(data).__name__ if data is not None else None,
        "modifiers": [m.type for m in obj.modifiers],
        "object_animation": _action_curves(obj),
    }
    if obj.type == "MESH":
        info["points"] = len(data.vertices)
        info["edges"] = len(data.edges)
        info["faces"] = len(data.polygons)
    elif obj.type == "POINTCLOUD":
        info["points"] = len(data.points)
        info["pointcloud_type"] = getattr(data, "type", None)  # Blender ≥ 5.3: GAUSSIAN_SPLAT for splats
    if data is not None and hasattr(data, "attributes"):
        info["attributes"] = sorted(a.name for a in data.attributes if not a.name.startswith("."))
    keys = getattr(data, "shape_keys", None) if data is not None else None
    if keys is not None:
        info["shape_keys"] = [k.name for k in keys.key_blocks]
        info["shape_key_animation"] = _action_curves(keys)
    for m in obj.modifiers:
        if m.type == "MESH_SEQUENCE_CACHE":
            info["cache"] = {
                "file": m.cache_file.filepath if m.cache_file else None,
                "object_path": m.object_path,
                "is_sequence": bool(m.cache_file.is_sequence) if m.cache_file else None,
            }
    return info


def world_points(obj: Any, depsgraph: Any) -> np.ndarray | None:
    """``[M, 3]`` float64 world positions of an evaluated mesh or point cloud, or None."""
    ev = obj.evaluated_get(depsgraph)
    if obj.type == "MESH":
        mesh = ev.to_mesh()
        try:
            co = np.empty(len(mesh.vertices) * 3, np.float32)
            mesh.vertices.foreach_get("co", co)
        finally:
            ev.to_mesh_clear()
    elif obj.type == "POINTCLOUD":
        attr = ev.data.attributes.get("position")
        if attr is None:
            return np.zeros((0, 3))
        co = np.empty(len(attr.data) * 3, np.float32)
        attr.data.foreach_get("vector", co)
    else:
        return None
    m = np.array(ev.matrix_world, np.float64)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def point_attribute(obj: Any, depsgraph: Any, names: tuple[str, ...]) -> np.ndarray | None:
    """``[M, C]`` float64 values of the first point-domain attribute of ``names`` (colours in
    Blender's scene-linear space), read from the evaluated object; None when it has none."""
    ev = obj.evaluated_get(depsgraph)
    attrs = ev.data.attributes if obj.type == "POINTCLOUD" else obj.data.attributes if obj.type == "MESH" else None
    if attrs is None:
        return None
    for name in names:
        attr = attrs.get(name)
        if attr is None or attr.domain != "POINT":
            continue
        prop, width = {
            "FLOAT": ("value", 1),
            "FLOAT_COLOR": ("color", 4),
            "BYTE_COLOR": ("color", 4),
            "FLOAT_VECTOR": ("vector", 3),
            "FLOAT4": ("vector", 4),
        }.get(attr.data_type, (None, 0))
        if prop is None:
            continue
        out = np.empty(len(attr.data) * width, np.float32)
        attr.data.foreach_get(prop, out)
        return out.reshape(-1, width).astype(np.float64)
    return None


def displayed_points(objects: list[Any], frame: float) -> tuple[list[str], np.ndarray]:
    """Names of the displayed geometry objects at ``frame`` and their world points, concatenated.

    An object counts as displayed when it is not hidden and its world matrix is not degenerate
    (glTF flipbooks hide a frame's node by scaling it to 0).
    """
    scene = bpy.context.scene
    whole = math.floor(frame)
    scene.frame_set(whole, subframe=frame - whole)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    names, chunks = [], []
    for obj in objects:
        if obj.hide_get() or obj.hide_viewport:
            continue
        ev = obj.evaluated_get(depsgraph)
        if abs(np.linalg.det(np.array(ev.matrix_world, np.float64)[:3, :3])) < DEGENERATE_DET:
            continue
        pts = world_points(obj, depsgraph)
        if pts is None:
            continue
        names.append(obj.name)
        chunks.append(pts)
    return names, (np.concatenate(chunks) if chunks else np.zeros((0, 3)))


def animated_range(objects: list[Any], imported_range: bool) -> tuple[int, int] | None:
    """Integer frame range to sample: the keyframes of every imported curve, else the scene's
    range when the importer set it (USD), else None (nothing animated)."""
    frames: list[float] = []
    for obj in objects:
        for curves in (_action_curves(obj), _action_curves(getattr(obj.data, "shape_keys", None))):
            for c in curves:
                frames.extend(c["key_frames"])
    if frames:
        return math.floor(min(frames)), math.ceil(max(frames))
    if imported_range:
        return bpy.context.scene.frame_start, bpy.context.scene.frame_end
    return None


def compare_attributes(expect: dict[str, np.ndarray], shown: list[Any]) -> dict[str, Any]:
    """Compare the expected ``colors`` ``[N, 3]`` (linear), ``radii`` ``[N]``, ``scales`` ``[N, 3]`` and
    ``opacities`` ``[N]`` (each when given) with the displayed objects' point attributes at the
    current frame. Blender 5.3 splats keep σ in ``scale`` and (DC, α) in ``radiance:base``."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    out: dict[str, Any] = {}
    checks = (
        ("colors", ("displayColor", "Color", "Col", "COLOR_0"), 0, 3),
        ("radii", ("radius",), 0, 1),
        ("opacities", ("displayOpacity", "radiance:base"), None, 1),
    )
    for key, attr_names, first, cols in checks:
        if key not in expect:
            continue
        values = [point_attribute(o, depsgraph, attr_names) for o in shown]
        if not values or any(v is None for v in values):
            out[f"{key}_max_abs_error"] = None
            out[f"{key}_problem"] = f"no point attribute named {' or '.join(attr_names)} on {[o.name for o in shown]}"
            continue
        # opacity: the last component (displayOpacity has one, radiance:base is DC then α)
        got = np.concatenate([v[:, -1:] if first is None else v[:, first : first + cols] for v in values])
        want = np.asarray(expect[key], np.float64).reshape(-1, cols)
        if got.shape != want.shape:
            out[f"{key}_max_abs_error"] = None
            out[f"{key}_problem"] = f"{got.shape[0]} values, expected {want.shape[0]}"
        else:
            out[f"{key}_max_abs_error"] = float(np.abs(got - want).max()) if got.size else 0.0
    if "quats" in expect and "scales" in expect:
        out.update(compare_covariances(expect, shown, depsgraph))
    return out


def quat_matrices(q: np.ndarray) -> np.ndarray:
    """``[N, 3, 3]`` rotation matrices of ``[N, 4]`` w, x, y, z quaternions (normalised first)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        1,
    )


def covariances(quats: np.ndarray, scales: np.ndarray, matrix: np.ndarray | None = None) -> np.ndarray:
    """``[N, 3, 3]`` M·R·diag(σ²)·Rᵀ·Mᵀ (M: an object's world 3×3, identity when None)."""
    r = quat_matrices(np.asarray(quats, np.float64))
    if matrix is not None:
        r = matrix @ r
    s2 = np.asarray(scales, np.float64) ** 2
    return r @ (s2[:, :, None] * np.transpose(r, (0, 2, 1)))


def compare_covariances(expect: dict[str, np.ndarray], shown: list[Any], depsgraph: Any) -> dict[str, Any]:
    """The splats' world covariances against the expected ``quats`` and ``scales``."""
    chunks = []
    for obj in shown:
        rot = point_attribute_raw(obj, depsgraph, "rotation", "QUATERNION", "value", 4)
        scale = point_attribute(obj, depsgraph, ("scale",))
        if rot is None or scale is None:
            return {
                "covariances_max_rel_error": None,
                "covariances_problem": f"no rotation and scale point attributes on {obj.name}",
            }
        chunks.append(covariances(rot, scale, np.array(obj.evaluated_get(depsgraph).matrix_world, np.float64)[:3, :3]))
    want = covariances(expect["quats"], expect["scales"])
    got = np.concatenate(chunks) if chunks else np.zeros((0, 3, 3))
    if got.shape != want.shape:
        return {
            "covariances_max_rel_error": None,
            "covariances_problem": f"{got.shape[0]} splats, expected {want.shape[0]}",
        }
    return {"covariances_max_rel_error": float(np.abs(got - want).max() / np.abs(want).max()) if got.size else 0.0}


def point_attribute_raw(
    obj: Any, depsgraph: Any, name: str, data_type: str, prop: str, width: int
) -> np.ndarray | None:
    """``[M, width]`` float64 values of the evaluated point cloud's attribute ``name`` of ``data_type``."""
    if obj.type != "POINTCLOUD":
        return None
    attr = obj.evaluated_get(depsgraph).data.attributes.get(name)
    if attr is None or attr.data_type != data_type or attr.domain != "POINT":
        return None
    out = np.empty(len(attr.data) * width, np.float32)
    attr.data.foreach_get(prop, out)
    return out.reshape(-1, width).astype(np.float64)


def compare(expect: dict[str, np.ndarray], objects: list[Any], is_usd: bool) -> dict[str, Any]:
    """Frame-by-frame comparison with the expected world positions."""
    scene = bpy.context.scene
    scene_fps = scene.render.fps / scene.render.fps_base
    times = np.asarray(expect["times"], np.float64)
    positions = np.asarray(expect["positions"], np.float64)
    fps = float(expect["fps"])
    tcps = float(expect["time_codes_per_second"]) if "time_codes_per_second" in expect else fps
    frames = []
    attribute_errors: dict[str, Any] = {}
    for k, t in enumerate(times):
        f = t * tcps if is_usd else t * scene_fps
        names, pts = displayed_points(objects, f)
        entry: dict[str, Any] = {
            "frame": k,
            "time": float(t),
            "blender_frame": round(float(f), 9),
            "displayed": names,
            "count": int(pts.shape[0]),
        }
        if pts.shape == positions[k].shape:
            err = np.abs(pts - positions[k])
            entry["max_abs_error"] = float(err.max()) if err.size else 0.0
        else:
            entry["max_abs_error"] = None
            entry["problem"] = f"{pts.shape[0]} displayed points, expected {positions[k].shape[0]}"
        if k == 0:
            attribute_errors = compare_attributes(expect, [o for o in objects if o.name in names])
        frames.append(entry)
    errors = [e["max_abs_error"] for e in frames]
    return {
        "frames": frames,
        "max_abs_error": None if any(e is None for e in errors) else max(errors, default=0.0),
        "asset_fps": fps,
        "scene_fps": scene_fps,
        # USD: Blender shows time code c at frame c and plays at the scene's fps, so real time runs
        # scene_fps / timeCodesPerSecond too fast; glTF seconds are converted with the scene's fps.
        "playback_speed": scene_fps / tcps if is_usd else 1.0,
        **attribute_errors,
    }


def render_coverage(path: Path, objects: list[Any], frame: float, out_dir: Path) -> dict[str, Any]:
    """Render ``frame`` with Cycles on the CPU (96×96, 1 sample, transparent film, uniform white
    world) from a camera framing the displayed points; returns the fraction of covered pixels.

    Tells whether the imported geometry is renderable at all: loose mesh vertices are not.
    """
    scene = bpy.context.scene
    names, pts = displayed_points(objects, frame)
    if len(pts) == 0:
        return {"frame": frame, "covered_fraction": 0.0, "note": "no displayed points"}
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, size = (lo + hi) / 2, float(max(hi - lo)) or 1.0
    cam = bpy.data.objects.new("check_camera", bpy.data.cameras.new("check_camera"))
    scene.collection.objects.link(cam)
    cam.location = (centre[0], centre[1] - 2.5 * size, centre[2])  # looking along +y (Blender: forward)
    cam.rotation_euler = (math.pi / 2, 0.0, 0.0)
    scene.camera = cam
    world = bpy.data.worlds.new("check_world")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[1].default_value = 1.0
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 1
    scene.render.resolution_x = scene.render.resolution_y = 96
    scene.render.film_transparent = True
    out_dir.mkdir(parents=True, exist_ok=True)
    scene.render.filepath = str(out_dir / f"{path.name}.frame{frame:g}.png")
    bpy.ops.render.render(write_still=True)
    image = bpy.data.images.load(scene.render.filepath)
    alpha = np.array(image.pixels[:], np.float32).reshape(-1, 4)[:, 3]
    bpy.data.objects.remove(cam)
    return {
        "frame": frame,
        "image": scene.render.filepath,
        "displayed": names,
        "covered_fraction": round(float((alpha > 0.01).mean()), 6),
    }


def check_file(
    path: Path, expect_path: Path | None, frames_arg: str | None, dump_dir: Path | None, render_dir: Path | None = None
) -> dict[str, Any]:
    """Import one file into an empty scene and describe the result (see the module docstring)."""
    log: list[str] = []
    with captured_output(log):
        bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    before_range = (scene.frame_start, scene.frame_end)
    log = []
    started = time.perf_counter()
    with captured_output(log):
        try:
            result = sorted(import_file(path))
            error = None
        except RuntimeError as exc:  # Blender raises RuntimeError when an operator reports an error
            result, error = ["CANCELLED"], str(exc)
    seconds = time.perf_counter() - started
    objects = list(bpy.data.objects)
    report: dict[str, Any] = {
        "file": str(path),
        "importer": importer_name(path),
        "result": result,
        "error": error,
        "import_seconds": round(seconds, 3),
        "log": log,
        "warnings": [line for line in log if any(w in line.lower() for w in ("warn", "error", "unsupported", "skipp"))],
        "scene": {
            "fps": scene.render.fps / scene.render.fps_base,
            "frame_start": scene.frame_start,
            "frame_end": scene.frame_end,
        },
        "objects": [describe_object(o) for o in objects],
    }
    is_usd = report["importer"] == "usd"
    if frames_arg:
        a, b = (int(x) for x in frames_arg.split(":"))
        rng: tuple[int, int] | None = (a, b)
    else:
        rng = animated_range(objects, imported_range=is_usd and (scene.frame_start, scene.frame_end) != before_range)
    sampled = []
    dumped: dict[str, np.ndarray] = {}
    eval_log: list[str] = []
    with captured_output(eval_log):
        for f in range(rng[0], rng[1] + 1) if rng else [scene.frame_current]:
            names, pts = displayed_points(objects, float(f))
            sampled.append(
                {
                    "blender_frame": f,
                    "displayed": names,
                    "count": int(pts.shape[0]),
                    "centroid": [round(float(c), 6) for c in pts.mean(axis=0)] if len(pts) else None,
                }
            )
            dumped[f"p{f}"] = pts
        centroids = [tuple(s["centroid"] or ()) for s in sampled]
        report["sampled_frames"] = sampled
        report["animates"] = len(set(centroids)) > 1
        if expect_path is not None:
            with np.load(expect_path) as z:
                expect = {k: z[k] for k in z.files}
            report["comparison"] = compare(expect, objects, is_usd)
        if render_dir is not None:
            report["render"] = render_coverage(path, objects, float(sampled[0]["blender_frame"]), render_dir)
    report["evaluation_log"] = eval_log
    if dump_dir is not None:
        dump_dir.mkdir(parents=True, exist_ok=True)
        np.savez(
            dump_dir / f"{path.name}.blender.npz", frames=np.array([s["blender_frame"] for s in sampled]), **dumped
        )
    return report


def main(argv: list[str] | None = None) -> int:
    """Check each file; print ``{"blender": version, "files": [report, ...]}`` as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path)
    parser.add_argument("--expect", type=Path, help="npz with times, positions (Blender world frame) and fps")
    parser.add_argument("--frames", help="integer frame range A:B to sample (default: the animated range)")
    parser.add_argument("--dump-dir", type=Path, help="write the sampled world positions here")
    parser.add_argument(
        "--render",
        type=Path,
        metavar="DIR",
        help="also render the first sampled frame with Cycles into DIR and report pixel coverage",
    )
    args = parser.parse_args(argv)
    reports = [check_file(p.resolve(), args.expect, args.frames, args.dump_dir, args.render) for p in args.files]
    print(json.dumps({"blender": bpy.app.version_string, "python": sys.version.split()[0], "files": reports}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
