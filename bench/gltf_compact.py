"""Benchmark: the compact animated GLB (``compact=True``) against our other animated outputs, same run.

The asset is the bundled figure (``animus3d_io.samples.figure_splats``) grown to ``--n`` splats
(copies with other seeds, σ shrunk by the cube root of the copy count so the density stays
realistic), in COLMAP's RDF frame, animated for ``--frames`` frames by the reference prior's
``sway`` motion (``animus3d_train.priors.motions.sway``: a turn about the vertical axis growing
with height, one period over the clip). Cases:

- ``sway-sh0``: offsets only (what the reference prior's motions bake), SH degree 0 — the
  like-for-like case: a ``.4dgs`` keyframe-delta file holds no SH bands either;
- ``sway-sh3``: the same with SH degree 3 (``.4dgs`` drops bands 1..3 with a warning: it holds less);
- ``sway-turn-sh0``: the splats' orientations turn with the motion too (a trained field's ``drot``
  head does this), so every frame also carries rotations.

For each case it writes, with the default options of each writer unless named: our plain GLB
(flipbook, float attributes), our compact GLB, the ``.4dgs`` (fourdgs 0.6: our writer's profile
``fine``, and ``default``, fourdgs's own CLI default, with coarser grids: 0.05 σ positions, 2e-3
quaternion components) and the PLY sequence (a folder of per-frame PLYs), and prints their sizes,
the ratios compact/.4dgs, the compact file's largest error per attribute against the asset (read back with
``load(..., to_frame="source")``) next to the bound docs/formats/gltf.md states, and the seconds
each write and the compact read took (one run each, for scale; not a speed claim).

    python bench/gltf_compact.py                        # 200,000 splats x 30 frames, all cases
    python bench/gltf_compact.py --n 20000 --frames 10 --cases sway-sh0

Needs ``fourdgs`` (``pip install 'animus3d[fourdgs]'``) for the ``.4dgs`` column and torch for the
reference motion (``animus3d_train``).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from _timing import footer, header

import animus3d_io
from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats
from animus3d_io.formats.gltf.compact import SCALE_MANTISSA_BITS, SH_EXPONENT
from animus3d_io.progress import set_enabled
from animus3d_io.quaternions import quat_multiply
from animus3d_io.samples import figure_splats

CASES = ("sway-sh0", "sway-sh3", "sway-turn-sh0")
COARSE = "compact GLB, position_bits=14"
FPS = 30.0


def big_figure(n: int, sh_degree: int) -> Splats:
    """``n`` splats: copies of the figure with seeds 0, 1, …, σ scaled by (1/copies)^(1/3)."""
    one = figure_splats(seed=0, sh_degree=sh_degree).count
    copies = math.ceil(n / one)
    parts = [figure_splats(seed=s, sh_degree=sh_degree) for s in range(copies)]

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts])[:n]

    shrink = (1.0 / copies) ** (1.0 / 3.0)
    sh = cat("sh")
    if sh_degree:
        rng = np.random.default_rng(1)
        sh[:, 1:] = rng.normal(scale=0.15, size=sh[:, 1:].shape).astype(np.float32)  # view-dependent detail
    return Splats(
        means=cat("means"), quats=cat("quats"), scales=cat("scales") * shrink, opacities=cat("opacities"), sh=sh
    )


def sway_motion(s: Splats, frames: int, turn: bool) -> BakedMotion:
    """The reference prior's ``sway`` (RDF: up is −y); with ``turn`` the orientations turn with it."""
    import torch

    from animus3d_train.priors.motions import sway, up_vector

    up = up_vector("RDF")
    means = torch.as_tensor(np.asarray(s.means, np.float32))
    heights = np.asarray(s.means, np.float64) @ up.numpy().astype(np.float64)
    heights = (heights - heights.min()) / max(float(np.ptp(heights)), 1e-8)
    offsets, quats = [], []
    for k in range(frames):
        u = k / (frames - 1)
        offsets.append(sway(means, u, up).numpy())
        if turn:
            half = 0.5 * 0.5 * heights * math.sin(2 * math.pi * u)  # sway's angle (amplitude 0.5), halved
            turn_q = np.concatenate([np.cos(half)[:, None], np.sin(half)[:, None] * up.numpy()[None, :]], axis=1)
            quats.append(quat_multiply(turn_q, np.asarray(s.quats, np.float64)))
    return BakedMotion(
        times=np.arange(frames) / FPS,
        offsets=np.stack(offsets).astype(np.float32),
        quats=np.stack(quats).astype(np.float32) if turn else None,
    )


def make_asset(case: str, n: int, frames: int) -> SplatAsset:
    s = big_figure(n, 3 if case.endswith("sh3") else 0)
    motion = sway_motion(s, frames, turn="turn" in case)
    return SplatAsset(s, motion, Metadata(name=case, fps=FPS, frame="RDF"))


def size_of(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def errors(asset: SplatAsset, back: SplatAsset) -> dict[str, float]:
    """Largest error per attribute over every frame (positions absolute, σ relative, quaternions as
    1 − |q·q'|)."""
    a, b = asset.baked_motion(), back.baked_motion()
    out = {"position": 0.0, "rotation": 0.0, "scale": 0.0, "opacity": 0.0, "sh": 0.0}
    for k in range(a.num_frames):
        fa, fb = a.frame_splats(k, asset.splats), b.frame_splats(k, back.splats)
        out["position"] = max(out["position"], float(np.abs(fa.means - fb.means).max()))
        dot = np.abs(np.einsum("ij,ij->i", fa.quats.astype(np.float64), fb.quats.astype(np.float64)))
        out["rotation"] = max(out["rotation"], float((1 - dot).max()))
        rel = np.abs(fb.scales.astype(np.float64) / np.maximum(fa.scales, 1e-30) - 1)
        out["scale"] = max(out["scale"], float(rel.max()))
        out["opacity"] = max(out["opacity"], float(np.abs(fa.opacities - fb.opacities).max()))
    out["sh"] = float(np.abs(asset.splats.sh - back.splats.sh).max())
    return out


def run_case(case: str, n: int, frames: int, work: Path) -> None:
    asset = make_asset(case, n, frames)
    print(f"\n{case}: {asset.count:,} splats x {frames} frames, SH degree {asset.splats.sh_degree}")
    files = {
        "plain GLB": work / f"{case}_plain.glb",
        "compact GLB": work / f"{case}_compact.glb",
        COARSE: work / f"{case}_compact14.glb",
        ".4dgs": work / f"{case}.4dgs",
        ".4dgs, profile=default": work / f"{case}_default.4dgs",
        "PLY sequence": work / f"{case}_frames",
    }
    seconds = {}
    seconds["plain GLB"] = timed(lambda: animus3d_io.save(asset, files["plain GLB"]))
    seconds["compact GLB"] = timed(lambda: animus3d_io.save(asset, files["compact GLB"], compact=True))
    seconds[COARSE] = timed(lambda: animus3d_io.save(asset, files[COARSE], compact=True, position_bits=14))
    try:
        import fourdgs  # noqa: F401

        with warnings.catch_warnings(record=True) as lost:
            warnings.simplefilter("always")
            seconds[".4dgs"] = timed(lambda: animus3d_io.save(asset, files[".4dgs"]))
            default = files[".4dgs, profile=default"]
            seconds[".4dgs, profile=default"] = timed(lambda: animus3d_io.save(asset, default, profile="default"))
        notes = sorted({" ".join(str(w.message).split())[:240] for w in lost})
    except ImportError:
        files.pop(".4dgs")
        files.pop(".4dgs, profile=default")
        notes = ["fourdgs is not installed: no .4dgs column"]
    seconds["PLY sequence"] = timed(lambda: animus3d_io.save(asset, files["PLY sequence"]))
    sizes = {k: size_of(p) for k, p in files.items()}
    per = asset.count * frames
    print(f"  {'output':<32} {'MB':>9} {'bytes/splat/frame':>18} {'write s':>8}")
    for k, v in sizes.items():
        print(f"  {k:<32} {v / 1e6:>9.2f} {v / per:>18.2f} {seconds[k]:>8.1f}")
    if ".4dgs" in sizes:
        print(f"  ratio compact GLB / .4dgs: {sizes['compact GLB'] / sizes['.4dgs']:.3f}")
        print(f"  ratio compact GLB (position_bits=14) / .4dgs: {sizes[COARSE] / sizes['.4dgs']:.3f}")
        default = sizes[".4dgs, profile=default"]
        print(f"  ratio compact GLB / .4dgs profile=default: {sizes['compact GLB'] / default:.3f}")
        print(f"  ratio compact GLB (position_bits=14) / .4dgs profile=default: {sizes[COARSE] / default:.3f}")
    print(f"  ratio compact GLB / plain GLB: {sizes['compact GLB'] / sizes['plain GLB']:.3f}")
    for note in notes:
        print(f"  .4dgs writer said: {note}")
    for name in ("compact GLB", COARSE):
        report_errors(asset, files[name], name)
    for p in files.values():
        if p.is_dir():
            shutil.rmtree(p)
        else:
            p.unlink()


def report_errors(asset: SplatAsset, path: Path, name: str) -> None:
    """Read ``path`` back (timed) and print its largest error per attribute next to the documented bound."""
    back = None

    def read() -> None:
        nonlocal back
        back = animus3d_io.load(path, to_frame="source")

    read_s = timed(read)
    err = errors(asset, back)
    step = json.loads(_json_chunk(path))["extensions"]["ANIMUS3D_splat_asset"]["compact"]["positionStep"]
    bounds = {
        "position": f"step/2 = {step / 2:.3g} (+ float32 rounding)",
        "rotation": "byte: 1-|q.q'| <= 1e-4",
        "scale": f"2^-{SCALE_MANTISSA_BITS} = {2.0**-SCALE_MANTISSA_BITS:.4f} relative",
        "opacity": f"1/510 = {1 / 510:.5f}",
        "sh": f"2^{SH_EXPONENT - 1} = {2.0 ** (SH_EXPONENT - 1):.6f}",
    }
    print(f"  {name}: read back in {read_s:.1f} s; largest error per attribute (bound):")
    for k, v in err.items():
        print(f"    {k:<9} {v:.3g}   ({bounds[k]})")
    median_sigma = float(np.median(asset.splats.scales))
    print(f"    (median sigma {median_sigma:.3g}: the position error is {err['position'] / median_sigma:.3f} sigma)")


def _json_chunk(path: Path) -> str:
    import struct

    with open(path, "rb") as fh:
        fh.seek(12)
        length, _ = struct.unpack("<II", fh.read(8))
        return fh.read(length).decode("utf-8")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200_000, help="splats (default 200,000)")
    parser.add_argument("--frames", type=int, default=30, help="frames (default 30)")
    parser.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, from {', '.join(CASES)}")
    args = parser.parse_args()
    set_enabled(False)
    header("compact animated GLB vs plain GLB, .4dgs and PLY sequence (sizes)", n=args.n, frames=args.frames)
    with tempfile.TemporaryDirectory(prefix="gltf_compact_") as tmp:
        for case in args.cases.split(","):
            if case not in CASES:
                raise SystemExit(f"unknown case {case!r}; choose from {CASES}")
            run_case(case, args.n, args.frames, Path(tmp))
    footer()


if __name__ == "__main__":
    main()
