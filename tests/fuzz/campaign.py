"""A fuzz campaign: make inputs, run them in workers, count the outcomes, keep the findings.

Input ``i`` of a kind is a function of ``(seed, kind, i)`` alone: its generator is seeded with that
text, picks one of the kind's seeds and mutates it (:func:`tests.fuzz.havoc.mutate_sample`). So a run
budgeted by input count is deterministic, and any input can be made again. Kinds take turns, input by
input; ``jobs`` shards (threads, each driving its own workers) split the sequence between them.

A crash in a crash-prone format (USD: :data:`animus3d_io.isolation.CRASH_PRONE_FORMATS`) is run again
with ``isolate=True``, as the CLI reads it; when that turns it into our located ``ParserCrashed`` error
it counts as ``our-error``, and is still counted (``contained``) and saved, so that a new class of
parser crash can get a cheap pre-check.
"""

from __future__ import annotations

import random
import shutil
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from animus3d_io.isolation import CRASH_PRONE_FORMATS

from . import findings, outcomes
from .havoc import mutate_sample
from .sample import Sample
from .seeds import Kind
from .worker import Worker

WARM = {"io": (), "train": ("tests.fuzz.targets:warm_train",)}
"""Worker group -> what its workers build once before capping their memory."""

ISOLATED_TARGET = "tests.fuzz.targets:load_asset_isolated"


@dataclass(frozen=True)
class FuzzConfig:
    """How long and how hard to fuzz.

    Attributes:
        seed: the campaign's seed (with the kind and index, it fixes every input).
        inputs_per_kind: stop after this many inputs of each kind (deterministic), or None.
        minutes: stop after this long, or None (one of the two budgets must be given).
        timeout_s: seconds one input may take before it is a ``timeout``.
        memory_mb: address space a worker may allocate beyond its imports before it is ``memory``.
        jobs: shards run side by side (each with its own workers).
        findings: where to save findings, or None to keep none on disk.
        max_per_signature: findings saved per signature (kind, outcome, type, raising line); all are counted.
        progress_s: seconds between progress lines.
        recheck_crashes: run a crash of a crash-prone format again with ``isolate=True``.
    """

    seed: int = 0
    inputs_per_kind: int | None = None
    minutes: float | None = None
    timeout_s: float = 10.0
    memory_mb: int = 2048
    jobs: int = 1
    findings: Path | None = None
    max_per_signature: int = 20
    progress_s: float = 30.0
    recheck_crashes: bool = True


@dataclass
class Finding:
    """The inputs that share one signature: how many, a message, and the folders saved."""

    signature: str
    outcome: str
    count: int = 0
    message: str = ""
    saved: list[str] = field(default_factory=list)


class Campaign:
    """One run over ``kinds``, from ``seeds`` (``{kind name: [Sample]}``)."""

    def __init__(self, config: FuzzConfig, kinds: Sequence[Kind], seeds: dict[str, list[Sample]]) -> None:
        if config.inputs_per_kind is None and config.minutes is None:
            raise ValueError("give inputs_per_kind or minutes")
        self.config = config
        self.kinds = [k for k in kinds if k.name in seeds]
        self.seeds = seeds
        self.counts: dict[str, Counter] = {k.name: Counter() for k in self.kinds}
        self.contained: Counter = Counter()
        self.findings: dict[str, Finding] = {}
        self.seconds_in_targets = 0.0
        self._lock = threading.Lock()
        self._started = 0.0

    # ----------------------------------------------------------------------------------- inputs
    def make_input(self, kind: Kind, index: int) -> Sample:
        """Input ``index`` of ``kind`` (the same for the same seed, every time)."""
        rng = random.Random(f"{self.config.seed}/{kind.name}/{index}")
        pool = self.seeds[kind.name]
        base = rng.choice(pool)
        sample = mutate_sample(rng, base, [s for s in pool if s is not base], kind.fixups)
        sample.notes.insert(0, f"seed {pool.index(base)} of {kind.name}")
        return sample

    # ------------------------------------------------------------------------------------ running
    def _one(self, kind: Kind, index: int, workers: dict[str, Worker], workdir: Path) -> None:
        sample = self.make_input(kind, index)
        path = sample.write_to(workdir / "input")
        names = findings.input_names(sample)
        worker = workers[kind.group]
        record = worker.run(kind.target, path, names, self.config.timeout_s)
        contained = None
        if record["outcome"] == outcomes.CRASH and kind.format in CRASH_PRONE_FORMATS and self.config.recheck_crashes:
            again = worker.run(ISOLATED_TARGET, path, names, self.config.timeout_s * 3)
            if again["outcome"] == outcomes.OUR_ERROR and again.get("type", "").endswith("ParserCrashed"):
                contained, record = record, {**again, "contained": record}
        self._count(kind, index, sample, record, contained)

    def _count(
        self, kind: Kind, index: int, sample: Sample, record: dict[str, Any], contained: dict[str, Any] | None
    ) -> None:
        with self._lock:
            self.counts[kind.name][record["outcome"]] += 1
            self.seconds_in_targets += float(record.get("seconds", 0.0))
            if contained is not None:
                self.contained[kind.name] += 1
            if record["outcome"] in outcomes.OK and contained is None:
                return
            shown = {**record, "outcome": "contained-crash"} if contained is not None else record
            key = outcomes.signature(kind.name, contained if contained is not None else record)
            found = self.findings.setdefault(key, Finding(key, shown["outcome"], message=record.get("message", "")))
            found.count += 1
            if self.config.findings is not None and len(found.saved) < self.config.max_per_signature:
                folder = findings.save(
                    self.config.findings, kind.name, kind.target, index, self.config.seed, sample, shown
                )
                found.saved.append(str(folder))

    def _shard(self, shard: int, deadline: float | None, stop: threading.Event) -> None:
        workdir = Path(tempfile.mkdtemp(prefix=f"animus3d-fuzz-{shard}-", dir=_scratch_root()))
        workers = {
            group: Worker(workdir / f"worker-{group}", self.config.memory_mb << 20, warm)
            for group, warm in WARM.items()
        }
        total = None if self.config.inputs_per_kind is None else self.config.inputs_per_kind * len(self.kinds)
        k = shard
        try:
            while not stop.is_set():
                if total is not None and k >= total:
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    break
                self._one(self.kinds[k % len(self.kinds)], k // len(self.kinds), workers, workdir)
                k += self.config.jobs
        finally:
            for worker in workers.values():
                worker.stop()
            shutil.rmtree(workdir, ignore_errors=True)

    def run(self, progress: Callable[[str], None] | None = print) -> dict[str, Any]:
        """Run to the budget; returns the report (:meth:`report`)."""
        self._started = time.monotonic()
        deadline = None if self.config.minutes is None else self._started + 60 * self.config.minutes
        stop = threading.Event()
        errors: list[BaseException] = []

        def shard_main(s: int) -> None:
            try:
                self._shard(s, deadline, stop)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                errors.append(exc)
                stop.set()

        threads = [threading.Thread(target=shard_main, args=(s,), daemon=True) for s in range(self.config.jobs)]
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                for t in threads:
                    t.join(self.config.progress_s / len(threads))
                if progress is not None and any(t.is_alive() for t in threads):
                    progress(self.progress_line())
        except KeyboardInterrupt:
            stop.set()
            for t in threads:
                t.join()
        if errors:
            raise errors[0]
        return self.report()

    # ------------------------------------------------------------------------------------ reports
    def totals(self) -> Counter:
        """Inputs per outcome, every kind together."""
        out: Counter = Counter()
        for c in self.counts.values():
            out.update(c)
        return out

    def progress_line(self) -> str:
        """``[fuzz] 3m10s 4,211 inputs (22.1/s) valid 1,200 our-error 3,011 findings 0``."""
        with self._lock:
            totals = self.totals()
        elapsed = time.monotonic() - self._started
        n = sum(totals.values())
        bad = sum(v for k, v in totals.items() if k not in outcomes.OK)
        return (
            f"[fuzz] {int(elapsed // 60)}m{int(elapsed % 60):02d}s {n:,} inputs ({n / max(elapsed, 1e-9):.1f}/s) "
            f"valid {totals[outcomes.VALID]:,} our-error {totals[outcomes.OUR_ERROR]:,} findings {bad:,}"
        )

    def report(self) -> dict[str, Any]:
        """Counts per kind and outcome, throughput, and the findings grouped by signature."""
        elapsed = time.monotonic() - self._started
        totals = self.totals()
        n = sum(totals.values())
        return {
            "seed": self.config.seed,
            "budget": {"inputs_per_kind": self.config.inputs_per_kind, "minutes": self.config.minutes},
            "limits": {
                "timeout_s": self.config.timeout_s,
                "memory_mb": self.config.memory_mb,
                "jobs": self.config.jobs,
            },
            "seconds": round(elapsed, 2),
            "inputs": n,
            "inputs_per_second": round(n / max(elapsed, 1e-9), 2),
            "outcomes": {o: totals[o] for o in outcomes.OUTCOMES},
            "kinds": {
                name: {
                    "seeds": len(self.seeds[name]),
                    "inputs": sum(c.values()),
                    "outcomes": {o: c[o] for o in outcomes.OUTCOMES if c[o]},
                    "contained_crashes": self.contained[name],
                }
                for name, c in self.counts.items()
            },
            "findings": [vars(f) for f in sorted(self.findings.values(), key=lambda f: -f.count)],
            "ok": all(k in outcomes.OK for k, v in totals.items() if v),
        }


def _scratch_root() -> str | None:
    """``/dev/shm`` (memory) for the inputs the workers read, when there is one."""
    shm = Path("/dev/shm")
    return str(shm) if shm.is_dir() else None
