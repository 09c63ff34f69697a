"""The fuzzer (``tests/fuzz``): its classifier on targets that crash, stall, blow up or raise, and a short
fixed-seed pass over every reader that must end with nothing but ``valid`` and ``our-error`` outcomes.

The pass is budgeted by input count, not time, so it tries the same inputs on every machine
(:data:`INPUTS_PER_KIND` was chosen for about a minute on a shared 2-core machine). A failure lists each
finding's signature and message, and where its input was saved; replay one with
``python bench/fuzz.py --replay FOLDER``. The long run is ``bench/fuzz.py`` (see docs/reliability.md).
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from animus3d_io.errors import FormatError
from tests.fuzz import findings, outcomes
from tests.fuzz.campaign import Campaign, FuzzConfig
from tests.fuzz.sample import Sample
from tests.fuzz.seeds import all_kinds, write_seeds
from tests.fuzz.worker import Worker

INPUTS_PER_KIND = 200
"""Inputs of each kind in the fixed-seed pass (11 kinds here: 2,200 inputs; ``bench/fuzz.py`` runs long campaigns)."""


# ------------------------------------------------------------------------ targets for the classifier
def segfault(path: Path) -> None:
    os.kill(os.getpid(), signal.SIGSEGV)


def loop_forever(path: Path) -> None:
    while True:
        time.sleep(0.01)


def allocate_too_much(path: Path) -> None:
    bytearray(64 << 30)


def raise_value_error(path: Path) -> None:
    raise ValueError("could not convert string to float: 'x'")


def raise_located(path: Path) -> None:
    raise FormatError("bad count", path=path, element="vertex", index=3)


def raise_unlocated(path: Path) -> None:
    raise FormatError("bad count")


def exit_quietly(path: Path) -> None:
    os._exit(7)


def read_fine(path: Path) -> None:
    path.read_bytes()


def read_invalid(path: Path) -> str:
    return "error: splats.scales[0]: value -1.0: σ must be ≥ 0"


@pytest.fixture(scope="module")
def worker(tmp_path_factory: pytest.TempPathFactory) -> Worker:
    w = Worker(tmp_path_factory.mktemp("worker"), memory_bytes=512 << 20, import_formats=False)
    yield w
    w.stop()


@pytest.fixture
def one_file(tmp_path: Path) -> Path:
    path = tmp_path / "walk.ply"
    path.write_bytes(b"ply\n")
    return path


CLASSIFIER_CASES = [
    ("segfault", outcomes.CRASH, "SIGSEGV"),
    ("loop_forever", outcomes.TIMEOUT, None),
    ("allocate_too_much", outcomes.MEMORY, "MemoryError"),
    ("raise_value_error", outcomes.RAW, "ValueError"),
    ("raise_located", outcomes.OUR_ERROR, "animus3d_io.errors.FormatError"),
    ("raise_unlocated", outcomes.UNLOCATED, "animus3d_io.errors.FormatError"),
    ("exit_quietly", outcomes.CRASH, "exit"),
    ("read_fine", outcomes.VALID, None),
    ("read_invalid", outcomes.INVALID, None),
]


@pytest.mark.parametrize(("target", "outcome", "kind"), CLASSIFIER_CASES, ids=[c[0] for c in CLASSIFIER_CASES])
def test_the_classifier_names_each_way_a_target_can_end(
    worker: Worker, one_file: Path, target: str, outcome: str, kind: str | None
) -> None:
    record = worker.run(f"tests.test_fuzz:{target}", one_file, ["walk.ply"], timeout=1.5)
    assert record["outcome"] == outcome, record
    if kind is not None:
        assert record.get("type") == kind, record
    if outcome == outcomes.RAW:
        assert "could not convert string to float" in record["message"] and "raise_value_error" in record["traceback"]
    # the worker is usable afterwards (restarted when it died, stalled or ran out of memory)
    assert worker.run("tests.test_fuzz:read_fine", one_file, ["walk.ply"], timeout=30.0)["outcome"] == outcomes.VALID


def test_a_worker_that_dies_at_its_memory_cap_in_native_code_is_memory_not_a_crash() -> None:
    record = outcomes.classify_death(-6, "terminate called after throwing an instance of 'std::bad_alloc'\n")
    assert record["outcome"] == outcomes.MEMORY
    assert outcomes.classify_death(-6, "Fatal Python error: Aborted\n")["outcome"] == outcomes.CRASH


def test_a_finding_is_saved_and_replays_to_the_same_outcome(worker: Worker, tmp_path: Path) -> None:
    sample = Sample({"seq/sequence.json": b"{}", "seq/frame_0000.ply": b"ply\n"}, "seq")
    path = sample.write_to(tmp_path / "input")
    record = worker.run("tests.test_fuzz:raise_value_error", path, findings.input_names(sample), timeout=5.0)
    folder = findings.save(
        tmp_path / "findings", "ply-sequence", "tests.test_fuzz:raise_value_error", 7, 0, sample, record
    )
    assert (folder / "input" / "seq" / "sequence.json").read_bytes() == b"{}"
    recorded, now = findings.replay(folder, timeout=5.0)
    assert recorded["outcome"] == now["outcome"] == outcomes.RAW and now["type"] == "ValueError"


# ------------------------------------------------------------------------------ the fixed-seed pass
@pytest.fixture(scope="module")
def kinds_and_seeds(tmp_path_factory: pytest.TempPathFactory):
    kinds, skipped = all_kinds()
    seeds, unwritten = write_seeds(kinds, tmp_path_factory.mktemp("seeds"))
    return kinds, seeds, {**skipped, **unwritten}


def test_inputs_are_a_function_of_seed_kind_and_index(kinds_and_seeds) -> None:
    kinds, seeds, _ = kinds_and_seeds
    campaign = Campaign(FuzzConfig(seed=3, inputs_per_kind=1), kinds, seeds)
    for kind in campaign.kinds:
        first, again = campaign.make_input(kind, 5), campaign.make_input(kind, 5)
        assert first.files == again.files and first.notes == again.notes
        assert campaign.make_input(kind, 6).notes != first.notes or campaign.make_input(kind, 6).files != first.files


@pytest.mark.slow
def test_a_fixed_seed_fuzz_pass_finds_only_valid_files_and_located_errors(kinds_and_seeds, tmp_path: Path) -> None:
    kinds, seeds, skipped = kinds_and_seeds
    config = FuzzConfig(
        seed=0,
        inputs_per_kind=INPUTS_PER_KIND,
        timeout_s=10.0,
        memory_mb=2048,
        findings=tmp_path / "findings",
        progress_s=3600,
    )
    report = Campaign(config, kinds, seeds).run(progress=None)
    lines = [
        f"{f['count']} x {f['signature']}: {f['message'][:300]!r} (saved: {f['saved'][:1]})" for f in report["findings"]
    ]
    assert report["ok"], "fuzz findings (replay with python bench/fuzz.py --replay FOLDER):\n" + "\n".join(lines)
    assert set(report["kinds"]) == set(seeds), skipped
    for name, row in report["kinds"].items():
        assert row["inputs"] == INPUTS_PER_KIND, (name, row)
        assert row["outcomes"].get(outcomes.VALID, 0) > 0, f"{name}: no mutated input was still valid: {row}"
        assert row["outcomes"].get(outcomes.OUR_ERROR, 0) > 0, f"{name}: no mutated input was refused: {row}"
    print(
        f"fuzz pass: {report['inputs']} inputs in {report['seconds']} s ({report['inputs_per_second']}/s); "
        f"skipped: {skipped or 'none'}"
    )
