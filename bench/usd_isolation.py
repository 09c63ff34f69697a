"""What containing OpenUSD's parser costs: the pre-checks and the child process, against a plain read.

Cases, each timed in a fresh subprocess (importing USD included, as a command would pay it), best of
``--repeats``:

- ``plain``: ``animus3d_io.load(file)`` in this process, no child (what the CLI did before);
- ``cli``: :func:`animus3d_io.isolation.contain` as ``animus3d info/validate/convert`` read USD now: the
  reader is forked before ``pxr`` is imported here, imports it in the child, and the asset comes back
  pickled through a pipe;
- ``isolate``: ``load(file, isolate=True)`` from a process that has imported ``pxr`` already (a Python
  API user): the child is spawned and imports everything afresh;
- ``guard``: :func:`animus3d_io.formats.usd_guard.check_usd_file` alone (part of every read).

The files are N random splats at SH degree 3 as ``.usdc`` and ``.usdz``, and a smaller ``.usda``
(text is parsed 100 times slower). Prints wall seconds and each case's ratio to ``plain``, then the
CPU seconds of the process and its children (steadier on a shared machine).

    python bench/usd_isolation.py                # 200k splats (usda: 20k), best of 3
    python bench/usd_isolation.py --n 50000 --repeats 1
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def make_asset(n: int, seed: int = 0):
    """N random valid splats at SH degree 3, static."""
    from animus3d_io import Metadata, SplatAsset, Splats

    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    splats = Splats(
        means=rng.normal(size=(n, 3)),
        quats=q,
        scales=rng.uniform(0.01, 0.1, (n, 3)),
        opacities=rng.uniform(0, 1, n),
        sh=rng.normal(size=(n, 16, 3)) * 0.1,
    )
    return SplatAsset(splats, None, Metadata(name="bench", frame="RUB"))


def _cpu() -> float:
    """CPU seconds of this process and of its waited-for children."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def worker(case: str, path: str) -> dict:
    """Runs inside the subprocess: one timed read."""
    sys.path.insert(0, str(REPO))
    import animus3d_io

    if case == "isolate":
        import pxr.Usd  # noqa: F401 - a caller that uses USD already, so the child must be spawned
    c0, t0 = _cpu(), time.perf_counter()
    if case == "plain":
        asset = animus3d_io.load(path)
    elif case == "cli":
        from animus3d_io.isolation import contain

        asset = contain("usd", path, animus3d_io.load, path)
    elif case == "isolate":
        asset = animus3d_io.load(path, isolate=True)
    elif case == "guard":
        from animus3d_io.formats.usd_guard import check_usd_file

        check_usd_file(path)
        asset = None
    else:
        raise SystemExit(f"unknown case {case}")
    seconds, cpu = time.perf_counter() - t0, _cpu() - c0
    if asset is not None and not asset.count:
        raise SystemExit("the asset did not come back whole")
    return {"seconds": seconds, "cpu": cpu}


def run_case(case: str, path: Path, repeats: int) -> tuple[float, float]:
    """Best wall seconds and best CPU seconds of ``repeats`` fresh subprocesses."""
    wall, cpu = [], []
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, __file__, "--worker", case, str(path)],
            capture_output=True,
            text=True,
            check=True,
            cwd=REPO,
        )
        result = json.loads(out.stdout.strip().splitlines()[-1])
        wall.append(result["seconds"])
        cpu.append(result["cpu"])
    return min(wall), min(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=200_000, help="splats in the usdc and usdz files")
    parser.add_argument("--usda-n", type=int, default=20_000, help="splats in the usda file")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sys.path.insert(0, str(REPO))
    import animus3d_io

    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (compare ratios on a shared machine)")
    with tempfile.TemporaryDirectory(prefix="bench-usd-iso-") as tmp:
        files = {}
        for suffix, n in ((".usdc", args.n), (".usdz", args.n), (".usda", args.usda_n)):
            path = Path(tmp) / f"bench{suffix}"
            animus3d_io.save(make_asset(n), path)
            files[suffix] = (path, n)
        for suffix, (path, n) in files.items():
            times = {case: run_case(case, path, args.repeats) for case in ("plain", "cli", "isolate", "guard")}
            (plain, plain_cpu) = times["plain"]
            wall = ", ".join(f"{case} {t:.3f} s ({t / plain:.2f}×)" for case, (t, _) in times.items())
            cpu = ", ".join(f"{case} {c:.3f} s ({c / plain_cpu:.2f}×)" for case, (_, c) in times.items())
            print(f"{suffix} {n} splats SH3, {path.stat().st_size / 1e6:.1f} MB\n  wall: {wall}\n  cpu:  {cpu}")
        print(
            "cli: the child forked before pxr is imported (animus3d info/validate/convert); isolate: "
            "load(isolate=True) with pxr already imported (spawned child); guard: the pre-checks alone"
        )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        print(json.dumps(worker(sys.argv[2], sys.argv[3])))
    else:
        main()
