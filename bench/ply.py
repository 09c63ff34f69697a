"""Benchmark: write and read N splats at SH degree 3 as a 3DGS PLY, against baselines in the same run.

Baselines, all on the same file and the same bytes:

- read: plyfile ``PlyData.read`` plus one ``np.stack`` per attribute group (what hand-written
  3DGS loaders do; no activation, no checks), and raw ``np.fromfile`` of the whole file (the floor);
- write: raw ``ndarray.tofile`` of the whole file's bytes, already encoded (the floor).

Targets: read within 2× of ``np.fromfile`` and write within 2× of ``tofile``. Timings are the
best of ``--repeat`` runs (default 5), each measurement warmed up once; the file sits in the page
cache for every reader, so this measures CPU and memory work, not disk. The machine's load average
is printed: on a shared machine, compare ratios, not absolute times, and prefer the CPU-time ratio.

    python bench/ply.py              # 1M splats
    python bench/ply.py --n 200000
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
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


def best(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """Best wall time and best CPU time (``process_time``) of ``repeat`` calls, in seconds.

    The CPU time is the steadier number on a shared machine: it does not count waiting for a core.
    """
    fn()  # warm-up: page cache, allocator, index caches
    wall, cpu = [], []
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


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
    parser.add_argument("--repeat", type=int, default=5, help="runs per measurement; the best is kept")
    args = parser.parse_args()
    splats = make_splats(args.n)
    with tempfile.TemporaryDirectory() as tmp:
        path, raw_path = Path(tmp) / "bench.ply", Path(tmp) / "raw.bin"
        t_write = best(lambda: ply.write_splats(splats, path), args.repeat)
        whole = np.fromfile(path, dtype=np.uint8)  # the same bytes, header included
        t_tofile = best(lambda: whole.tofile(raw_path), args.repeat)
        t_read = best(lambda: ply.read_splats(path), args.repeat)
        t_fromfile = best(lambda: np.fromfile(path, dtype=np.uint8), args.repeat)
        t_plyfile = best(lambda: plyfile_loader(path), args.repeat)
        got, _ = ply.read_splats(path)
        size_mb = path.stat().st_size / 1e6
        width = len(ply.read_header(path).element("vertex").properties)
    if not np.array_equal(got.sh, splats.sh):
        raise SystemExit("bench: the read-back SH differ from what was written")
    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"PLY, N={args.n:,} splats, SH degree 3 ({width} float32/splat, {size_mb:.1f} MB), "
          f"best of {args.repeat}; load average {load} on {os.cpu_count()} CPUs")
    print(f"{'operation':40s} {'wall s':>7s} {'cpu s':>7s} {'MB/s':>6s}  {'ratio (wall / cpu)':s}")
    rows = [
        ("write  animus3d ply.write_splats", t_write, t_tofile, "x tofile"),
        ("write  raw ndarray.tofile (floor)", t_tofile, None, ""),
        ("read   animus3d ply.read_splats", t_read, t_fromfile, "x fromfile"),
        ("read   plyfile + np.stack per group", t_plyfile, None, ""),
        ("read   raw np.fromfile (floor)", t_fromfile, None, ""),
    ]
    for name, (wall, cpu), base, what in rows:
        ratio = f"{wall / base[0]:.2f} / {cpu / base[1]:.2f}{what}" if base else ""
        print(f"{name:40s} {wall:7.3f} {cpu:7.3f} {size_mb / wall:6.0f}  {ratio}")
    print(f"read: animus3d is {t_plyfile[0] / t_read[0]:.1f}x faster than plyfile + np.stack (wall)")
    for what, ours, floor in (("read", t_read, t_fromfile), ("write", t_write, t_tofile)):
        ok = {True: "met", False: "NOT met"}
        print(f"target {what} <= 2x floor: wall {ours[0] / floor[0]:.2f}x ({ok[ours[0] <= 2 * floor[0]]}), "
              f"cpu {ours[1] / floor[1]:.2f}x ({ok[ours[1] <= 2 * floor[1]]})")


if __name__ == "__main__":
    main()
