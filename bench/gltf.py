"""Benchmark: write and read N splats at SH degree 3 as GLB, against baselines in the same run.

Every group runs its cases interleaved (A, B, C, B, C, A, …; ``bench/_timing.py``) after one
untimed warm-up round, each call timed by ``time.perf_counter`` the same way; output files are
deleted (untimed) before every write. Printed: median seconds, the ratio of medians against the
group's baseline, the range of per-round ratios (the noise) and the load average before and after.

Groups and their baselines:

- write, in this process: ``animus3d_io.save`` of an asset already in glTF's frame (RUB) and of one
  in COLMAP's RDF (frame change and SH rotation fused into the write), against writing the same
  arrays' bytes with ``ndarray.tofile`` the way ``save`` writes, durably (temporary file, ``fsync``,
  rename, ``fsync`` of the folder: the floor); the same write without ``fsync`` is shown too;
- read, in this process: ``animus3d_io.load`` of those files (as stored, and ``to_frame="source"``
  back to RDF), against ``np.fromfile`` of the same file (the floor);
- PLY → GLB as whole processes on both sides: ``python -m animus3d_io --quiet convert in.ply
  out.glb`` against splat-transform's CLI (``node tools/node/node_modules/@playcanvas/
  splat-transform/bin/cli.mjs -q -w in.ply out.glb``), with ``python -c "import animus3d_io"`` and
  ``node -e 0`` as the start-up cost of each side (shown, not subtracted). Ours syncs its output to
  the disk (``save`` is durable), splat-transform does not;
- with ``--frames F`` > 0: an animation of F frames written as morph targets and as a flipbook,
  against the durable raw write of the same arrays, and read back against ``np.fromfile``.

    python bench/gltf.py                       # 1M splats, 5 repeats, 8 frames
    python bench/gltf.py --n 200000 --frames 4 --repeats 9

Flags: ``--n`` splats (default 1,000,000), ``--repeats`` (old name ``--repeat``) timed rounds per
group (default 5), ``--frames`` animation frames (default 8; 0 skips the animation group).
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
from _timing import Process, durable_write, footer, header, interleaved, python, ratios, report

import animus3d_io
from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats
from animus3d_io.transforms import convert_frame

ROOT = Path(__file__).resolve().parents[1]
SPLAT_TRANSFORM = ROOT / "tools" / "node" / "node_modules" / "@playcanvas" / "splat-transform"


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
        motion = BakedMotion(
            times=np.arange(frames) / 24.0, offsets=(rng.normal(size=(frames, n, 3)) * 0.01).astype(np.float32)
        )
    return SplatAsset(splats, motion, Metadata(name="bench", fps=24.0 if frames else None, frame="RDF"))


def raw_write(asset: SplatAsset, path: Path, durable: bool = False) -> None:
    """The floor: the same arrays' bytes written with numpy (no conversion, no layout).

    ``durable``: as ``animus3d_io.save`` writes (temporary file, ``fsync``, rename, ``fsync`` of the
    folder); the like-for-like floor of ``save``, which is durable.
    """

    def write(fh) -> None:
        s = asset.splats
        for a in (s.means, s.quats, s.scales, s.opacities, s.sh):
            a.tofile(fh)
        if asset.motion is not None:
            asset.motion.offsets.tofile(fh)

    if durable:
        durable_write(path, write)
    else:
        with open(path, "wb") as fh:
            write(fh)


def splat_transform_version() -> str | None:
    """The installed splat-transform's version, or None when it (or node) is missing."""
    package = SPLAT_TRANSFORM / "package.json"
    if not package.exists() or shutil.which("node") is None:
        return None
    return json.loads(package.read_text())["version"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="number of splats (default 1,000,000)")
    parser.add_argument(
        "--repeats",
        "--repeat",
        type=int,
        default=5,
        help="interleaved timed rounds per group (default 5; --repeat: old name)",
    )
    parser.add_argument("--frames", type=int, default=8, help="animation frames (default 8; 0: no animation group)")
    args = parser.parse_args()
    st_version = splat_transform_version()
    header(
        f"GLB, N={args.n:,} splats, SH degree 3",
        **{"splat-transform": st_version or "not installed"},
    )
    asset = make_asset(args.n, 0)
    rub = convert_frame(asset, "RUB")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ply, raw, raw_sync = tmp / "in.ply", tmp / "raw.bin", tmp / "raw-sync.bin"
        glb = {"RUB": tmp / "rub.glb", "RDF": tmp / "rdf.glb"}
        animus3d_io.save(asset, ply)
        outputs = {"raw": raw, "sync": raw_sync, "RUB": glb["RUB"], "RDF": glb["RDF"]}
        unlink = lambda name: outputs[name].unlink(missing_ok=True) if name in outputs else None

        writes = interleaved(
            {
                "sync": lambda: raw_write(asset, raw_sync, durable=True),
                "raw": lambda: raw_write(asset, raw),
                "RUB": lambda: animus3d_io.save(rub, glb["RUB"], validate=False),
                "RDF": lambda: animus3d_io.save(asset, glb["RDF"], validate=False),
            },
            repeats=args.repeats,
            prepare=unlink,
        )
        mib = lambda path: f"{path.stat().st_size / 2**20:.1f} MiB"
        print(f"write (GLB {mib(glb['RUB'])}, raw arrays {mib(raw)})")
        report(
            writes,
            "sync",
            {
                "sync": "raw numpy write + fsync (floor)",
                "raw": "raw numpy write, no fsync",
                "RUB": "save GLB, asset already in RUB",
                "RDF": "save GLB from RDF (frame change fused)",
            },
            unit="× floor",
        )

        reads = interleaved(
            {
                "raw": lambda: np.fromfile(glb["RDF"], dtype=np.uint8),
                "RUB": lambda: animus3d_io.load(glb["RUB"]),
                "RDF": lambda: animus3d_io.load(glb["RDF"]),
                "RDF→RDF": lambda: animus3d_io.load(glb["RDF"], to_frame="source"),
            },
            repeats=args.repeats,
        )
        print("read")
        report(
            reads,
            "raw",
            {
                "raw": "raw np.fromfile (floor)",
                "RUB": "load GLB written from RUB",
                "RDF": "load GLB written from RDF, as stored",
                "RDF→RDF": "load it with to_frame='source' (RDF)",
            },
            unit="× raw",
        )

        print("PLY → GLB, whole processes on both sides")
        ours_out, st_out = tmp / "cli.glb", tmp / "st.glb"
        processes = {
            "ours": Process(python("-m", "animus3d_io", "--quiet", "convert", str(ply), str(ours_out))),
            "python": Process(python("-c", "import animus3d_io")),
        }
        if st_version:
            cli = SPLAT_TRANSFORM / "bin" / "cli.mjs"
            processes["st"] = Process(["node", str(cli), "-q", "-w", str(ply), str(st_out)])
            processes["node"] = Process(["node", "-e", "0"])
        outs = {"ours": ours_out, "st": st_out}
        convert = interleaved(
            processes,
            repeats=args.repeats,
            prepare=lambda name: outs[name].unlink(missing_ok=True) if name in outs else None,
        )
        labels = {
            "ours": "python -m animus3d_io convert",
            "python": "  start-up: python -c 'import animus3d_io'",
            "st": f"splat-transform {st_version} CLI",
            "node": "  start-up: node -e 0",
        }
        peaks = {k: f"peak RSS {np.median(p.peak_mb):.0f} MB" for k, p in processes.items()}
        if st_version:
            report(convert, "st", labels, unit="× splat-transform")
            r, lo, hi = ratios(convert, "ours", "st")
            print(
                f"ours PLY→GLB takes {r:.2f}× splat-transform's time, whole process both (per round {lo:.2f}–{hi:.2f}; "
                f"target ≤ 1: {'met' if r <= 1 else 'NOT met'})"
            )
            print(f"  {peaks['ours']} (ours), {peaks['st']} (splat-transform)")
            print(
                f"  GLB size: ours {ours_out.stat().st_size / 2**20:.1f} MiB, "
                f"splat-transform {st_out.stat().st_size / 2**20:.1f} MiB"
            )
        else:
            report(convert, "python", labels, unit="× start-up")
            print("splat-transform is not installed (tools/node: npm ci): no ratio")

        if args.frames:
            anim = make_asset(args.n, args.frames)
            files = {"sync": raw_sync, "raw": raw, "morph": tmp / "morph.glb", "flipbook": tmp / "flipbook.glb"}
            anim_writes = interleaved(
                {
                    "sync": lambda: raw_write(anim, raw_sync, durable=True),
                    "raw": lambda: raw_write(anim, raw),
                    "morph": lambda: animus3d_io.save(anim, files["morph"], validate=False, animation="morph"),
                    "flipbook": lambda: animus3d_io.save(anim, files["flipbook"], validate=False, animation="flipbook"),
                },
                repeats=args.repeats,
                prepare=lambda name: files[name].unlink(missing_ok=True),
            )
            sizes = ", ".join(f"{k} {mib(files[k])}" for k in ("raw", "morph", "flipbook"))
            print(f"animation, {args.frames} frames, write ({sizes})")
            report(
                anim_writes,
                "sync",
                {
                    "sync": "raw numpy write + fsync (floor)",
                    "raw": "raw numpy write, no fsync",
                    "morph": "save GLB, morph targets",
                    "flipbook": "save GLB, flipbook",
                },
                unit="× floor",
            )
            anim_reads = interleaved(
                {
                    "raw": lambda: np.fromfile(files["morph"], dtype=np.uint8),
                    "morph": lambda: animus3d_io.load(files["morph"]),
                    "flipbook": lambda: animus3d_io.load(files["flipbook"]),
                },
                repeats=args.repeats,
            )
            print(f"animation, {args.frames} frames, read (floor: np.fromfile of the morph file)")
            report(
                anim_reads,
                "raw",
                {"raw": "raw np.fromfile (floor)", "morph": "load GLB, morph targets", "flipbook": "load, flipbook"},
                unit="× raw",
            )
    footer()


if __name__ == "__main__":
    main()
