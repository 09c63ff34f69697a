"""Findings on disk: every input outside ``valid`` / ``our-error``, saved so that it can be replayed.

A finding is a folder ``<findings>/<kind>/<outcome>-<index>-<digest>/`` holding the input's files under
``input/`` and ``outcome.json`` (the kind, the target, the outcome record with its traceback, the
mutations that made it, the seed and index that reproduce it). Replay one with::

    python bench/fuzz.py --replay <findings>/<kind>/<outcome>-…
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Any

from .sample import Sample
from .worker import Worker


def save(root: Path, kind: str, target: str, index: int, seed: int, sample: Sample, record: dict[str, Any]) -> Path:
    """Write one finding under ``root``; returns its folder."""
    folder = root / kind / f"{record['outcome']}-{index:07d}-{sample.digest()}"
    sample.write_to(folder / "input")
    meta = {
        "kind": kind,
        "target": target,
        "entry": sample.entry,
        "seed": seed,
        "index": index,
        "record": record,
        "mutations": sample.notes,
        "replay": f"python bench/fuzz.py --replay {folder}",
    }
    (folder / "outcome.json").write_text(json.dumps(meta, indent=1) + "\n")
    return folder


def replay(
    folder: Path, timeout: float = 10.0, memory_bytes: int = 2 << 30, target: str | None = None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(recorded, now)``: the finding's recorded outcome, and its outcome when run again in a fresh worker.

    Args:
        folder: a finding folder written by :func:`save`.
        timeout: seconds the input may take.
        memory_bytes: the worker's address-space headroom.
        target: another target to run it with (e.g. ``tests.fuzz.targets:load_asset_isolated``).
    """
    folder = Path(folder)
    meta = json.loads((folder / "outcome.json").read_text())
    warm = ["tests.fuzz.targets:warm_train"] if meta["kind"] == "checkpoint" else []
    sample = Sample.read_from(folder / "input", meta["entry"])
    with tempfile.TemporaryDirectory(prefix="animus3d-fuzz-replay-") as tmp:
        worker = Worker(Path(tmp) / "worker", memory_bytes, warm)
        try:
            path = sample.write_to(Path(tmp) / "input")
            names = input_names(sample)
            now = worker.run(target or meta["target"], path, names, timeout)
        finally:
            worker.stop()
    return meta["record"], now


def input_names(sample: Sample) -> list[str]:
    """The names an error about ``sample`` may give to locate itself: its entry and every file and folder."""
    names = {sample.entry.rsplit("/", 1)[-1]}
    for name in sample.files:
        names.update(part for part in name.split("/") if part)
    return sorted(names)
