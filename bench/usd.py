"""USD speed and memory: animus3d_io against NVIDIA's gsplat2usd and the raw-bytes floor, same run.

Every case is a whole child process, timed from here by ``time.perf_counter`` around the process
(start-up and importing USD included, on both sides alike); peak memory is the child's own maximum
RSS (``os.wait4``). The cases of each group run interleaved (A, B, A, B, …, order rotating every
round; ``bench/_timing.py``) after one untimed warm-up round; outputs are deleted (untimed) before
every write. Printed: median seconds and peak RSS, the ratio of medians against the group's
baseline, the range of per-round ratios (the noise) and the load average before and after.

Groups:

1. PLY → usdc, ``--static`` splats at SH degree 3: ``python -m animus3d_io --quiet convert in.ply
   out.usdc`` against ``python -m gsplat2USD -i in.ply -o out.usdc`` (when installed).
2. usdc → asset, that file: ``animus3d_io.load`` in a child process against the floor, a child
   that imports the same modules (numpy, animus3d_io, ``pxr.Usd``) and reads the file's bytes with
   ``np.fromfile``.
3. ``--animated`` splats × ``--frames`` frames (animated positions), from arrays in an ``.npz``:
   write usdc against the floor (a child that loads the same ``.npz``, imports the same modules and
   writes the arrays' bytes with ``tofile``, durably as ``save`` does: temporary file, ``fsync``,
   rename, ``fsync`` of the folder); then read it back against ``np.fromfile`` likewise.

Ours syncs its outputs to the disk (``save`` and ``convert`` are durable); gsplat2usd does not.

    python bench/usd.py                 # 200k static, 100k × 32 animated, 5 repeats
    python bench/usd.py --repeats 3
    python bench/usd.py --quick         # 20k / 10k splats, for a smoke run

Flags: ``--static`` (default 200,000), ``--animated`` (default 100,000), ``--frames`` (default 32),
``--repeats`` timed rounds per group (default 5), ``--quick``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
from _timing import Process, durable_write, footer, header, interleaved, python, ratios, report

REPO = Path(__file__).resolve().parents[1]
SPLAT_FLOATS = 3 + 4 + 3 + 1 + 48  # means, quats, scales, opacity, SH degree 3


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


def make_npz(path: Path, n: int, frames: int, seed: int = 1) -> None:
    """The animated asset's arrays, float32, uncompressed."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    np.savez(
        path,
        means=rng.normal(size=(n, 3)).astype(np.float32),
        quats=q.astype(np.float32),
        scales=rng.uniform(0.01, 0.1, (n, 3)).astype(np.float32),
        opacities=rng.uniform(0, 1, n).astype(np.float32),
        sh=(rng.normal(size=(n, 16, 3)) * 0.1).astype(np.float32),
        times=np.arange(frames) / 24.0,
        offsets=(rng.normal(size=(frames, n, 3)) * 0.01).astype(np.float32),
    )


def worker(case: str, src: str, dst: str) -> None:
    """Runs in the child process: one operation, the same imports for ours and the floor."""
    sys.path.insert(0, str(REPO))
    from pxr import Usd  # noqa: F401  (the floor imports USD too: both sides pay for it)

    import animus3d_io as a3

    if case == "floor-read":
        np.fromfile(src, dtype=np.uint8)
    elif case == "ours-read":
        asset = a3.load(src)
        _ = asset.splats.sh.sum()
        if asset.motion is not None:
            _ = asset.motion.offsets.sum()
    elif case in ("floor-write", "ours-write"):
        arrays = dict(np.load(src))
        if case == "floor-write":  # durable, as save writes: temporary file, fsync, rename, fsync the folder
            durable_write(Path(dst), lambda fh: [a.tofile(fh) for a in arrays.values()])
            return
        from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats

        splats = Splats(**{k: arrays[k] for k in ("means", "quats", "scales", "opacities", "sh")})
        motion = BakedMotion(times=arrays["times"], offsets=arrays["offsets"])
        a3.save(SplatAsset(splats, motion, Metadata(name="walk", fps=24.0, frame="RUB")), dst)
    else:
        raise SystemExit(f"unknown case {case}")


def child(case: str, src: Path | str, dst: Path | str) -> Process:
    return Process(python(__file__, "--worker", case, str(src), str(dst)))


def gsplat2usd_version() -> str | None:
    try:
        import gsplat2USD  # noqa: F401
    except ImportError:
        return None
    try:
        return version("gsplat2usd")
    except PackageNotFoundError:
        return "?"


def peaks(processes: dict[str, Process]) -> str:
    return ", ".join(f"{k} {np.median(p.peak_mb):.0f} MB" for k, p in processes.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes for a smoke run")
    parser.add_argument("--static", type=int, default=200_000, help="splats of the static case")
    parser.add_argument("--animated", type=int, default=100_000, help="splats of the animated case")
    parser.add_argument("--frames", type=int, default=32, help="frames of the animated case")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved timed rounds per group (default 5)")
    args = parser.parse_args()
    n_static, n_anim = (20_000, 10_000) if args.quick else (args.static, args.animated)
    theirs_version = gsplat2usd_version()
    header(
        f"USD: {n_static:,} splats SH 3 static; {n_anim:,} splats × {args.frames} frames animated",
        gsplat2usd=theirs_version or "not installed",
    )
    with tempfile.TemporaryDirectory(prefix="bench-usd-") as tmp:
        tmp = Path(tmp)
        ply, ours_usdc, theirs_usdc = tmp / "static.ply", tmp / "ours.usdc", tmp / "theirs.usdc"
        make_ply(ply, n_static)

        convert = {"ours": Process(python("-m", "animus3d_io", "--quiet", "convert", str(ply), str(ours_usdc)))}
        if theirs_version:
            convert["gsplat2usd"] = Process(python("-m", "gsplat2USD", "-i", str(ply), "-o", str(theirs_usdc)))
        outs = {"ours": ours_usdc, "gsplat2usd": theirs_usdc}
        times = interleaved(convert, repeats=args.repeats, prepare=lambda name: outs[name].unlink(missing_ok=True))
        raw_static = n_static * SPLAT_FLOATS * 4
        size = ours_usdc.stat().st_size
        print(f"1. PLY → usdc, {n_static:,} splats (peak RSS: {peaks(convert)})")
        if theirs_version:
            report(
                times,
                "gsplat2usd",
                {"ours": "animus3d convert", "gsplat2usd": f"gsplat2usd {theirs_version}"},
                unit="× gsplat2usd",
            )
            r, lo, hi = ratios(times, "gsplat2usd", "ours")
            mem = np.median(convert["ours"].peak_mb) / np.median(convert["gsplat2usd"].peak_mb)
            print(
                f"   animus3d_io is {r:.1f}× faster (per round {lo:.1f}–{hi:.1f}), "
                f"at {mem:.2f}× gsplat2usd's peak memory"
            )
            print(f"   usdc size: ours {size / 1e6:.1f} MB, gsplat2usd {theirs_usdc.stat().st_size / 1e6:.1f} MB")
        else:
            report(times, "ours", {"ours": "animus3d convert"})
            print("   gsplat2usd is not installed: no baseline (pip install --no-deps gsplat2usd)")
        print(f"   ours: {size / 1e6:.1f} MB = {size / raw_static:.3f}× raw float32 ({raw_static / 1e6:.1f} MB)")

        read = {"floor": child("floor-read", ours_usdc, "-"), "ours": child("ours-read", ours_usdc, "-")}
        times = interleaved(read, repeats=args.repeats)
        print(f"2. usdc → asset, {n_static:,} splats (peak RSS: {peaks(read)})")
        report(times, "floor", {"floor": "floor: imports + np.fromfile", "ours": "animus3d_io.load"}, unit="× floor")

        npz, anim, raw = tmp / "walk.npz", tmp / "walk.usdc", tmp / "walk.bin"
        make_npz(npz, n_anim, args.frames)
        write = {"floor": child("floor-write", npz, raw), "ours": child("ours-write", npz, anim)}
        outs = {"floor": raw, "ours": anim}
        times = interleaved(write, repeats=args.repeats, prepare=lambda name: outs[name].unlink(missing_ok=True))
        print(f"3. write {n_anim:,} splats × {args.frames} frames (peak RSS: {peaks(write)})")
        report(
            times,
            "floor",
            {"floor": "floor: imports + load .npz + tofile + fsync", "ours": "load .npz + animus3d_io.save"},
            unit="× floor",
        )
        read = {"floor": child("floor-read", anim, "-"), "ours": child("ours-read", anim, "-")}
        times = interleaved(read, repeats=args.repeats)
        print(f"   read it back (peak RSS: {peaks(read)})")
        report(times, "floor", {"floor": "floor: imports + np.fromfile", "ours": "animus3d_io.load"}, unit="× floor")
        asize = anim.stat().st_size
        raw_anim = n_anim * SPLAT_FLOATS * 4 + args.frames * n_anim * 3 * 4
        print(
            f"   usdc {asize / 1e6:.1f} MB = {asize / raw_anim:.3f}× raw float32 ({raw_anim / 1e6:.1f} MB; the usdc "
            "also holds per-frame extents and the Points fallback's positions)"
        )
    footer()


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        worker(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        main()
