"""Wall time of ``animus3d demo`` as a user runs it: a whole process, imports and writing included.

    python bench/demo.py [--repeats 3] [--threads 1 2] [--iters 200]

Each repeat runs the demo once per thread count, interleaved (1, 2, 1, 2, …), so a change in the
machine's load hits both alike. Prints, per run, the wall and CPU seconds and the 1-minute load
average before it; then the median wall time per thread count and its ratio to the first thread
count's (the baseline, measured in the same run and timed the same way). The README's "about a
minute" figure comes from this script. Not a test: a shared machine is noisy, so read the medians.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_demo(threads: int, iters: int, out: Path) -> tuple[float, float]:
    """``(wall seconds, CPU seconds of the child)`` of one ``animus3d --quiet demo`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    cmd = [
        sys.executable,
        "-m",
        "animus3d_io",
        "--quiet",
        "demo",
        "-o",
        str(out),
        "--threads",
        str(threads),
        "--iters",
        str(iters),
    ]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"demo failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts (first: baseline)")
    parser.add_argument("--iters", type=int, default=200, help="MSD steps (the demo's default is 200)")
    parser.add_argument("--out", type=Path, default=None, help="also write the results as JSON here")
    args = parser.parse_args()
    walls: dict[int, list[float]] = {t: [] for t in args.threads}
    runs = []
    print(f"cpus {os.cpu_count()}, python {sys.version.split()[0]}, {args.iters} MSD steps")
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for t in args.threads:
                load = os.getloadavg()[0]
                wall, cpu = run_demo(t, args.iters, Path(tmp) / f"demo_{r}_{t}")
                walls[t].append(wall)
                runs.append({"repeat": r, "threads": t, "wall_s": wall, "cpu_s": cpu, "load_before": load})
                print(
                    f"  repeat {r}  threads {t}:  wall {wall:6.1f} s  cpu {cpu:6.1f} s  (load before {load:.2f})",
                    flush=True,
                )
    base = statistics.median(walls[args.threads[0]])
    summary = {}
    for t in args.threads:
        med = statistics.median(walls[t])
        summary[t] = {"median_wall_s": med, "ratio_to_baseline": med / base}
        print(f"threads {t}: median wall {med:.1f} s, {med / base:.2f}× the {args.threads[0]}-thread median")
    if args.out:
        args.out.write_text(json.dumps({"runs": runs, "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
