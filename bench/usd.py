"""USD speed: animus3d_io vs NVIDIA's gsplat2usd, measured in the same run.

Cases (each in a fresh subprocess, so peak memory is that process's own maximum RSS):

1. PLY → usdc, 200k splats at SH degree 3, static: ``animus3d_io.load(ply)`` + ``save(usdc)``
   against ``python -m gsplat2USD -i ply -o usdc`` on the same PLY (when installed).
2. usdc → asset read of that file.
3. 100k splats × 32 frames (animated positions): write usdc and read it back.

Each case is timed as the fastest of ``--repeats`` runs (3 by default, for ours and gsplat2usd
alike); every run includes importing USD. Prints seconds, peak RSS and the usdc size against the
raw float32 bytes, then the ratios.

    python bench/usd.py            # the default sizes, best of 3 (about 1.5 minutes on 2 cores)
    python bench/usd.py --repeats 1
    python bench/usd.py --quick    # 20k / 10k splats, for a smoke run
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def make_ply(path: Path, n: int, seed: int = 0) -> None:
    """A random INRIA 3DGS PLY with SH degree 3 (f_dc + 45 f_rest)."""
    import plyfile

    rng = np.random.default_rng(seed)
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    names += [f"f_rest_{i}" for i in range(45)] + ["opacity", "scale_0", "scale_1", "scale_2"]
    names += ["rot_0", "rot_1", "rot_2", "rot_3"]
    data = np.zeros(n, dtype=[(k, "<f4") for k in names])
    for k in names:
        data[k] = rng.normal(size=n).astype(np.float32)
    for k in ("nx", "ny", "nz"):
        data[k] = 0
    for k in ("scale_0", "scale_1", "scale_2"):
        data[k] = rng.uniform(-6, -2, size=n)
    plyfile.PlyData([plyfile.PlyElement.describe(data, "vertex")]).write(str(path))


def worker(case: str, src: str, dst: str, n: int, frames: int) -> dict:
    """Runs inside the subprocess: one timed operation, then its peak RSS."""
    sys.path.insert(0, str(REPO))
    import animus3d_io as a3

    t0 = time.perf_counter()
    if case == "ours-convert":
        asset = a3.load(src)
        a3.save(asset, dst)
    elif case == "ours-read":
        asset = a3.load(src)
        _ = asset.splats.sh.sum()
    elif case == "ours-animated-write":
        from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats

        rng = np.random.default_rng(1)
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        splats = Splats(means=rng.normal(size=(n, 3)), quats=q, scales=rng.uniform(0.01, 0.1, (n, 3)),
                        opacities=rng.uniform(0, 1, n), sh=rng.normal(size=(n, 16, 3)) * 0.1)
        motion = BakedMotion(times=np.arange(frames) / 24.0,
                             offsets=rng.normal(size=(frames, n, 3)).astype(np.float32) * 0.01)
        asset = SplatAsset(splats, motion, Metadata(name="walk", fps=24.0, frame="RUB"))
        t0 = time.perf_counter()
        a3.save(asset, dst)
    elif case == "ours-animated-read":
        asset = a3.load(src)
        _ = asset.motion.offsets.sum()
    elif case == "gsplat2usd":
        from gsplat2USD.ply_reader import read_ply
        from gsplat2USD.usd_writer import write_gaussian_splat_usd

        write_gaussian_splat_usd(read_ply(src), dst, source_file=src)
    else:
        raise SystemExit(f"unknown case {case}")
    return {"seconds": time.perf_counter() - t0, "peak_mb": _peak_mb()}


def run_case(case: str, src: Path | str, dst: Path | str, n: int = 0, frames: int = 0, repeats: int = 1) -> dict:
    """The fastest of ``repeats`` fresh subprocesses (each includes importing USD), with its peak RSS."""
    best = None
    for _ in range(repeats):
        out = subprocess.run([sys.executable, __file__, "--worker", case, str(src), str(dst), str(n), str(frames)],
                             capture_output=True, text=True, check=True)
        result = json.loads(out.stdout.strip().splitlines()[-1])
        if best is None or result["seconds"] < best["seconds"]:
            best = result
    return best


def have_gsplat2usd() -> bool:
    try:
        import gsplat2USD  # noqa: F401
    except ImportError:
        return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes for a smoke run")
    parser.add_argument("--static", type=int, default=200_000)
    parser.add_argument("--animated", type=int, default=100_000)
    parser.add_argument("--frames", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs (ours and gsplat2usd)")
    args = parser.parse_args()
    n_static, n_anim = (20_000, 10_000) if args.quick else (args.static, args.animated)
    with tempfile.TemporaryDirectory(prefix="bench-usd-") as tmp:
        tmp = Path(tmp)
        ply = tmp / "static.ply"
        make_ply(ply, n_static)
        raw_static = n_static * (3 + 4 + 3 + 1 + 48) * 4
        ours = run_case("ours-convert", ply, tmp / "ours.usdc", repeats=args.repeats)
        read = run_case("ours-read", tmp / "ours.usdc", "-", repeats=args.repeats)
        size = (tmp / "ours.usdc").stat().st_size
        print(f"static {n_static} splats SH3  PLY→usdc  animus3d_io: {ours['seconds']:.2f} s, "
              f"peak {ours['peak_mb']:.0f} MB; usdc {size / 1e6:.1f} MB = {size / raw_static:.3f}× raw float32 "
              f"({raw_static / 1e6:.1f} MB)")
        print(f"static {n_static} splats SH3  usdc→asset animus3d_io: {read['seconds']:.2f} s, "
              f"peak {read['peak_mb']:.0f} MB")
        if have_gsplat2usd():
            theirs = run_case("gsplat2usd", ply, tmp / "theirs.usdc", repeats=args.repeats)
            tsize = (tmp / "theirs.usdc").stat().st_size
            print(f"static {n_static} splats SH3  PLY→usdc  gsplat2usd:  {theirs['seconds']:.2f} s, "
                  f"peak {theirs['peak_mb']:.0f} MB; usdc {tsize / 1e6:.1f} MB")
            print(f"ratio: animus3d_io is {theirs['seconds'] / ours['seconds']:.1f}× faster, "
                  f"peak memory {ours['peak_mb'] / theirs['peak_mb']:.2f}× gsplat2usd's")
        else:
            print("gsplat2usd is not installed: no baseline (pip install --no-deps gsplat2usd)")
        anim_path = tmp / "walk.usdc"
        w = run_case("ours-animated-write", "-", anim_path, n_anim, args.frames, repeats=args.repeats)
        r = run_case("ours-animated-read", anim_path, "-", repeats=args.repeats)
        asize = anim_path.stat().st_size
        raw_anim = n_anim * (3 + 4 + 3 + 1 + 48) * 4 + args.frames * n_anim * 3 * 4
        print(f"animated {n_anim} splats × {args.frames} frames  write {w['seconds']:.2f} s "
              f"(peak {w['peak_mb']:.0f} MB), read {r['seconds']:.2f} s (peak {r['peak_mb']:.0f} MB); "
              f"usdc {asize / 1e6:.1f} MB = {asize / raw_anim:.3f}× raw float32 ({raw_anim / 1e6:.1f} MB)")
        print("(the animated usdc also holds per-frame extents and the Points fallback's positions)")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        case, src, dst, n, frames = sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]), int(sys.argv[6])
        print(json.dumps(worker(case, src, dst, n, frames)))
    else:
        main()
