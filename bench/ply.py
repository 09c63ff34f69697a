"""Benchmark: write and read N splats at SH degree 3 as a 3DGS PLY, against baselines in the same run.

Baselines, all on the same file and the same bytes, timed the same way (``time.perf_counter``
around one call in this process):

- read: raw ``np.fromfile`` of the whole file (the floor), and plyfile ``PlyData.read`` plus one
  ``np.stack`` per attribute group (what hand-written 3DGS loaders do; no activation, no checks);
- write: raw ``ndarray.tofile`` of the whole file's bytes, already encoded (the floor).

The cases of each group run interleaved (A, B, C, B, C, A, …; ``bench/_timing.py``) after one
untimed warm-up round; every output file is deleted (untimed) before each write, and the file
being read sits in the page cache for every reader, so this measures CPU and memory work, not
the disk. Printed: median seconds, the ratio of medians against the floor, the range of the
per-round ratios (the noise), and the load average before and after. Targets: read and write
within 2× of the floor.

    python bench/ply.py                    # 1M splats, 5 interleaved repeats
    python bench/ply.py --n 200000 --repeats 9

Flags: ``--n`` splats (default 1,000,000), ``--repeats`` (old name ``--repeat``) timed rounds per
group (default 5).
"""

from __future__ import annotations

import argparse
import tempfile
from importlib.metadata import version
from pathlib import Path

import numpy as np
from _timing import footer, header, interleaved, ratios, report, speedup
from plyfile import PlyData

from animus3d_io import Splats
from animus3d_io.formats import ply


def make_splats(n: int, seed: int = 0) -> Splats:
    """N random valid splats at SH degree 3."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Splats(
        means=rng.normal(size=(n, 3)).astype(np.float32),
        quats=q.astype(np.float32),
        scales=np.exp(rng.uniform(-6, 0, size=(n, 3))).astype(np.float32),
        opacities=rng.uniform(0, 1, n).astype(np.float32),
        sh=(rng.normal(size=(n, 16, 3)) * 0.3).astype(np.float32),
    )


def plyfile_loader(path: Path) -> dict[str, np.ndarray]:
    """The usual hand-written loader: plyfile, then one np.stack per attribute group."""
    v = PlyData.read(str(path))["vertex"].data
    rest = [f"f_rest_{j}" for j in range(45)]
    return {
        "means": np.stack([v["x"], v["y"], v["z"]], axis=1),
        "dc": np.stack([v[f"f_dc_{c}"] for c in range(3)], axis=1),
        "rest": np.stack([v[r] for r in rest], axis=1).reshape(-1, 3, 15),
        "opacity": np.asarray(v["opacity"]),
        "scales": np.stack([v[f"scale_{i}"] for i in range(3)], axis=1),
        "rots": np.stack([v[f"rot_{i}"] for i in range(4)], axis=1),
    }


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
    args = parser.parse_args()
    splats = make_splats(args.n)
    with tempfile.TemporaryDirectory() as tmp:
        path, out, raw_out = Path(tmp) / "bench.ply", Path(tmp) / "out.ply", Path(tmp) / "raw.bin"
        ply.write_splats(splats, path)
        whole = np.fromfile(path, dtype=np.uint8)  # the same bytes, header included
        size_mb = path.stat().st_size / 1e6
        width = len(ply.read_header(path).element("vertex").properties)
        header(
            f"PLY, N={args.n:,} splats, SH degree 3 ({width} float32/splat, {size_mb:.1f} MB)",
            plyfile=version("plyfile"),
        )

        outputs = {"tofile": raw_out, "ours": out}
        writes = interleaved(
            {"tofile": lambda: whole.tofile(raw_out), "ours": lambda: ply.write_splats(splats, out)},
            repeats=args.repeats,
            prepare=lambda name: outputs[name].unlink(missing_ok=True),
        )
        reads = interleaved(
            {
                "fromfile": lambda: np.fromfile(path, dtype=np.uint8),
                "ours": lambda: ply.read_splats(path),
                "plyfile": lambda: plyfile_loader(path),
            },
            repeats=args.repeats,
        )
        got, _ = ply.read_splats(path)
        if not np.array_equal(got.sh, splats.sh):
            raise SystemExit("bench: the read-back SH differ from what was written")
        if out.read_bytes() != path.read_bytes():
            raise SystemExit("bench: two writes of the same splats differ")
    print("write")
    report(
        writes, "tofile", {"tofile": "raw ndarray.tofile (floor)", "ours": "animus3d ply.write_splats"}, unit="× tofile"
    )
    print("read")
    report(
        reads,
        "fromfile",
        {
            "fromfile": "raw np.fromfile (floor)",
            "ours": "animus3d ply.read_splats",
            "plyfile": "plyfile + np.stack per group",
        },
        unit="× fromfile",
    )
    print(f"read: animus3d is {speedup(reads, 'plyfile', 'ours')} faster than plyfile + np.stack")
    for what, times, floor in (("read", reads, "fromfile"), ("write", writes, "tofile")):
        r, lo, hi = ratios(times, "ours", floor)
        print(f"target {what} <= 2x {floor}: {r:.2f}x ({'met' if r <= 2 else 'NOT met'}; per round {lo:.2f}–{hi:.2f})")
    footer()


if __name__ == "__main__":
    main()
