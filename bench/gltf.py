"""Benchmark: write and read N splats at SH degree 3 as GLB, against baselines in the same run.

Baselines: writing/reading the same number of raw bytes with numpy, and splat-transform's GLB
writer on the same PLY (``tools/node``). Prints seconds and ratios (ours / baseline).

    python bench/gltf.py            # 1M splats
    python bench/gltf.py --n 200000 --frames 4
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import animus3d_io
from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats
from animus3d_io.transforms import convert_frame

ROOT = Path(__file__).resolve().parents[1]
SPLAT_TRANSFORM = ROOT / "tools" / "node" / "node_modules" / ".bin" / "splat-transform"


def make_asset(n: int, frames: int, seed: int = 0) -> SplatAsset:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    splats = Splats(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        quats=q,
        scales=rng.uniform(0.001, 0.1, size=(n, 3)).astype(np.float32),
        opacities=rng.uniform(0.01, 0.99, size=n).astype(np.float32),
        sh=(rng.normal(size=(n, 16, 3)) * 0.3).astype(np.float32),
    )
    motion = None
    if frames:
        motion = BakedMotion(times=np.arange(frames) / 24.0,
                             offsets=(rng.normal(size=(frames, n, 3)) * 0.01).astype(np.float32))
    return SplatAsset(splats, motion, Metadata(name="bench", fps=24.0 if frames else None, frame="RDF"))


def timed(fn, repeat: int = 1, remove: Path | None = None) -> float:
    """Best wall time of ``repeat`` calls; ``remove`` is deleted before each (not timed)."""
    best = float("inf")
    for _ in range(repeat):
        if remove is not None and remove.exists():
            remove.unlink()
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def raw_write(asset: SplatAsset, path: Path) -> None:
    """The floor: the same arrays' bytes written with numpy (no conversion, no layout)."""
    s = asset.splats
    with open(path, "wb") as fh:
        for a in (s.means, s.quats, s.scales, s.opacities, s.sh):
            a.tofile(fh)
        if asset.motion is not None:
            asset.motion.offsets.tofile(fh)


def load_average() -> str:
    """The 1-minute load average (other jobs share the cores: a ratio is only as good as its run)."""
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--frames", type=int, default=0, help="also time a morph animation with this many frames")
    parser.add_argument("--repeat", type=int, default=2, help="best of this many runs for every timing")
    args = parser.parse_args()
    asset = make_asset(args.n, 0)
    print(f"{args.n:,} splats, SH degree 3; best of {args.repeat}; load average {load_average()} at start")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ply, glb, raw = tmp / "in.ply", tmp / "ours.glb", tmp / "raw.bin"
        animus3d_io.save(asset, ply)
        rub = convert_frame(asset, "RUB")
        inputs = {"RUB": rub, "RDF": asset}  # RDF: the frame change (with SH) happens while writing
        t_raw = timed(lambda: raw_write(asset, raw), args.repeat, raw)
        t_write = {code: timed(lambda a=a: animus3d_io.save(a, glb, validate=False), args.repeat, glb)
                   for code, a in inputs.items()}
        t_read: dict[str, float] = {}
        for code, a in inputs.items():
            animus3d_io.save(a, glb, validate=False)
            t_read[code] = timed(lambda: animus3d_io.load(glb), args.repeat)  # as stored: RUB
        # the RDF file read back in the frame it was written from (a full frame change on read)
        t_read["RDF→RDF"] = timed(lambda: animus3d_io.load(glb, frame="source"), args.repeat)
        t_raw_read = timed(lambda: np.fromfile(glb, dtype=np.uint8), args.repeat)
        t_raw = min(t_raw, timed(lambda: raw_write(asset, raw), args.repeat, raw))  # again, after ours
        t_ply_glb = timed(lambda: animus3d_io.save(animus3d_io.load(ply), glb, validate=False), args.repeat, glb)
        size = glb.stat().st_size
        print(f"  GLB size {size / 2**20:.1f} MiB (raw arrays {raw.stat().st_size / 2**20:.1f} MiB)")
        print(f"  raw numpy write        {t_raw:7.3f} s")
        for code in inputs:
            note = "already in glTF's frame" if code == "RUB" else "RDF→RUB change, SH included, fused into the write"
            ratio = t_write[code] / t_raw
            print(f"  ours write GLB, {code}   {t_write[code]:7.3f} s   ratio vs raw write {ratio:5.2f}x (target ≤ 2)"
                  f"  [{note}]")
        print(f"  raw numpy read         {t_raw_read:7.3f} s")
        notes = {"RUB": "file written from RUB", "RDF": "file written from RDF, read as stored (RUB)",
                 "RDF→RDF": "file written from RDF, read with frame='source' (converted back)"}
        for code, note in notes.items():
            ratio = t_read[code] / t_raw_read
            print(f"  ours read GLB, {code:7s} {t_read[code]:7.3f} s   ratio vs raw read  {ratio:5.2f}x  [{note}]")
        if SPLAT_TRANSFORM.exists() and shutil.which("node"):
            st_out = tmp / "st.glb"
            cmd = [str(SPLAT_TRANSFORM), "-q", "-w", str(ply), str(st_out)]
            t_st = timed(lambda: subprocess.run(cmd, check=True, capture_output=True), args.repeat, st_out)
            print(f"  splat-transform PLY→GLB {t_st:7.3f} s")
            print(f"  ours PLY→GLB           {t_ply_glb:7.3f} s   ratio vs splat-transform {t_ply_glb / t_st:5.2f}x "
                  "(target ≤ 1)")
            t_st_read = timed(lambda: animus3d_io.load(st_out), 1)
            print(f"  ours read their GLB    {t_st_read:7.3f} s")
        else:
            print(f"  ours PLY→GLB           {t_ply_glb:7.3f} s   (splat-transform not installed: no ratio)")
        if args.frames:
            anim = make_asset(args.n, args.frames)
            t_raw_a = timed(lambda: raw_write(anim, raw), args.repeat, raw)
            t_anim = timed(lambda: animus3d_io.save(anim, glb, validate=False), args.repeat, glb)
            t_anim_read = timed(lambda: animus3d_io.load(glb), args.repeat)
            print(f"  morph, {args.frames} frames: write {t_anim:.3f} s ({t_anim / t_raw_a:.2f}x raw), "
                  f"read {t_anim_read:.3f} s, {glb.stat().st_size / 2**20:.1f} MiB")
    print(f"  load average {load_average()} at the end")


if __name__ == "__main__":
    main()
