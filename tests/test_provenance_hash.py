"""The provenance hash: ``known_sha256`` lets a caller that just hashed a file spare the reader a second
pass, and never hands back a digest for bytes that changed."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import pytest

import animus3d_io
from animus3d_io import provenance
from animus3d_io.batch.work import run_job
from tests.strategies import random_asset

WRONG = "ab" * 32
"""A digest no file here has: returned only when the hint is used."""


@pytest.fixture
def later(monkeypatch):
    """The clock ten seconds ahead, so that files written by the test count as settled."""
    now = time.time_ns
    monkeypatch.setattr(provenance.time, "time_ns", lambda: now() + 10_000_000_000)


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_just_written_file_is_not_settled(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"x" * 100)
    assert provenance.settled_identity(path) is None


def test_the_hint_holds_inside_the_block_only(tmp_path, later):
    path = tmp_path / "a.bin"
    path.write_bytes(b"x" * 100)
    identity = provenance.settled_identity(path)
    assert identity is not None
    with provenance.known_sha256(identity, WRONG):
        assert provenance.file_sha256(path) == WRONG
        assert provenance.source_record(path) == {"source": "a.bin", "source_sha256": WRONG}
    assert provenance.file_sha256(path) == _sha(path) != WRONG
    with provenance.known_sha256(None, WRONG):  # an unsettled file adds nothing
        assert provenance.file_sha256(path) == _sha(path)


def test_a_write_inside_the_block_is_hashed_again_even_with_its_old_size_and_mtime(tmp_path, later):
    path = tmp_path / "a.bin"
    path.write_bytes(b"x" * 100)
    st = path.stat()
    identity = provenance.settled_identity(path)
    with provenance.known_sha256(identity, WRONG):
        time.sleep(0.02)  # past the file system's timestamp tick
        path.write_bytes(b"y" * 100)  # same size
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))  # same modification time; the change time moves
        assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
        assert provenance.file_sha256(path) == _sha(path) == hashlib.sha256(b"y" * 100).hexdigest()


def test_a_batch_worker_reads_its_input_once_for_the_hash_and_records_the_same_digest(tmp_path, later, monkeypatch):
    source = tmp_path / "a.ply"
    animus3d_io.save(random_asset(seed=0, n=8), source)
    opened: list[Path] = []
    real_open = open

    def counting_open(file, *args, **kwargs):  # noqa: ANN001, ANN202
        opened.append(Path(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(provenance, "open", counting_open, raising=False)  # file_sha256's open
    out = tmp_path / "a.usda"
    payload = {
        "id": "a",
        "op": "convert",
        "input": str(source),
        "outputs": [{"text": "a.usda", "path": str(out), "format": "usd", "options": {}}],
        "log": str(tmp_path / "logs" / "a.log"),
    }
    result = run_job(payload)
    assert result["status"] == "done", result
    assert opened.count(source) == 1  # the fingerprint; the reader's provenance hash used it
    assert result["input"]["sha256"] == _sha(source)
    assert animus3d_io.load(out).metadata.provenance["source_sha256"] == _sha(source)
    opened.clear()
    assert animus3d_io.load(source).metadata.provenance["source_sha256"] == _sha(source)
    assert opened.count(source) == 1  # outside a job, the reader hashes the file itself
