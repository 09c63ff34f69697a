"""Shared timing for the I/O benchmarks: interleaved repeats, medians, ratios, the machine's load.

The development machine has 2 CPU cores shared with other people, so absolute times swing with
load. Every benchmark therefore:

- times its case and its baseline the same way (``time.perf_counter`` around one call; a whole
  process is timed as a whole process on both sides, see :class:`Process`);
- runs them interleaved, A, B, A, B, …, rotating the order every round (:func:`interleaved`), so
  a burst of load hits both sides rather than one;
- reports the median of the repeats and the ratio of medians against the baseline, plus the
  smallest and largest per-round ratio (ours / baseline in the same round) as the noise
  (:func:`report`);
- prints the load average before and after, the CPU count and the Python and numpy versions
  (:func:`header`, :func:`footer`).
"""

from __future__ import annotations

import gc
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np

Times = dict[str, list[float]]


def load_average() -> str:
    """``os.getloadavg()`` as ``"1.23 1.10 0.98"`` (1, 5 and 15 minutes)."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def header(title: str, **extra: object) -> None:
    """Print the benchmark's title, the machine and the load average at the start."""
    print(title)
    print(
        f"  machine: {os.cpu_count()} CPUs ({platform.machine()}), python {platform.python_version()}, "
        f"numpy {np.__version__}" + "".join(f", {k} {v}" for k, v in extra.items())
    )
    print(f"  load average at start: {load_average()}")


def footer() -> None:
    """Print the load average at the end."""
    print(f"  load average at end:   {load_average()}")


def interleaved(
    cases: Mapping[str, Callable[[], object]],
    repeats: int = 5,
    warmup: int = 1,
    prepare: Callable[[str], None] | None = None,
) -> Times:
    """Time every case ``repeats`` times, interleaved, and return ``{name: [seconds, …]}``.

    Round ``r`` runs the cases in their order rotated by ``r`` (A B C, B C A, C A B, …), so no case
    always runs first or right after the same neighbour. ``warmup`` untimed rounds come first (page
    cache, allocator, imports, cached tables). Before every call, untimed: ``prepare(name)`` if given
    (e.g. delete the output file, so every writer starts from the same state) and ``gc.collect()``.
    Each call is timed by ``time.perf_counter`` immediately around it, nothing else.
    """
    names = list(cases)
    times: Times = {name: [] for name in names}
    for r in range(warmup + repeats):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            if prepare is not None:
                prepare(name)
            gc.collect()
            t0 = time.perf_counter()
            cases[name]()
            dt = time.perf_counter() - t0
            if r >= warmup:
                times[name].append(dt)
    return times


def median(values: Sequence[float]) -> float:
    return statistics.median(values)


def ratios(times: Times, name: str, baseline: str) -> tuple[float, float, float]:
    """(ratio of medians, smallest and largest per-round ratio) of ``name`` against ``baseline``."""
    per_round = [a / b for a, b in zip(times[name], times[baseline])]
    return median(times[name]) / median(times[baseline]), min(per_round), max(per_round)


def report(times: Times, baseline: str, labels: Mapping[str, str] | None = None, unit: str = "× baseline") -> None:
    """Print median / min / max seconds of every case and its ratio against ``baseline``.

    The ratio is the ratio of the medians; ``[lo–hi]`` is the range of the per-round ratios (each
    case against the baseline of the same round), which shows how noisy the run was.
    """
    labels = labels or {}
    n = len(next(iter(times.values())))
    width = max(len(labels.get(k, k)) for k in times)
    print(
        f"  {'case':{width}s}  {'median s':>9s} {'min s':>8s} {'max s':>8s}  ratio of medians [per-round min–max],"
        f" {n} interleaved repeats"
    )
    for name, values in times.items():
        label = labels.get(name, name)
        row = f"  {label:{width}s}  {median(values):9.3f} {min(values):8.3f} {max(values):8.3f}  "
        if name == baseline:
            row += "1 (baseline)"
        else:
            r, lo, hi = ratios(times, name, baseline)
            row += f"{r:.2f}{unit} [{lo:.2f}–{hi:.2f}]"
        print(row)


def speedup(times: Times, slow: str, fast: str) -> str:
    """``"6.2× (per round 5.9–6.6)"``: how many times faster ``fast`` is than ``slow``."""
    per_round = [a / b for a, b in zip(times[slow], times[fast])]
    return f"{median(times[slow]) / median(times[fast]):.2f}× (per round {min(per_round):.2f}–{max(per_round):.2f})"


class Process:
    """A whole command run as a child process: call it to run it once; timed like any other case.

    stdout is discarded and stderr kept in a temporary file (shown if the command fails). The
    child's peak resident memory (``ru_maxrss`` from ``os.wait4``, the child alone) of every run is
    appended to ``peak_mb``; that measurement happens after the child has exited, so it costs the
    timing nothing beyond the wait every subprocess call does anyway.
    """

    def __init__(self, cmd: Sequence[str], env: Mapping[str, str] | None = None):
        self.cmd = [str(c) for c in cmd]
        self.env = None if env is None else {**os.environ, **env}
        self.peak_mb: list[float] = []

    def __call__(self) -> None:
        with tempfile.TemporaryFile() as err:
            proc = subprocess.Popen(
                self.cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err, env=self.env
            )
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            if proc.returncode != 0:
                err.seek(0)
                raise RuntimeError(
                    f"{' '.join(self.cmd)} exited {proc.returncode}:\n{err.read().decode(errors='replace')[-4000:]}"
                )
        self.peak_mb.append(usage.ru_maxrss / 1024.0)  # Linux: KiB


def durable_write(path: Path, write: Callable[[BinaryIO], object]) -> None:
    """Write ``path`` the way ``animus3d_io.save`` does: beside it, ``fsync``, rename, ``fsync`` the folder.

    The floor for a durable save: ``write(fh)`` gets the open temporary file.
    """
    tmp = path.with_name(f".{path.name}.bench-tmp")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def python(*args: str) -> list[str]:
    """A command line running this interpreter (``sys.executable``) with ``args``."""
    return [sys.executable, *args]
