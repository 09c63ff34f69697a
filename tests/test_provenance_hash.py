"""The provenance digest: every reader records the BLAKE3 of the bytes it read (``source_blake3``), a Python
without ``blake3`` records SHA-256 under its own key, and the batch ledger keeps SHA-256 fingerprints."""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import blake3
import pytest

import animus3d_io
from animus3d_io import provenance
from animus3d_io.batch.work import run_job
from animus3d_io.formats.ply_sequence import MANIFEST
from tests.strategies import random_asset


def _b3(path: Path) -> str:
    return blake3.blake3(path.read_bytes()).hexdigest()


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


READERS = ["a.ply", "a.compressed.ply", "a.spz", "a.splat", "a.sog"]
"""One file of each single-file format whose reader computes the record (USD and glTF carry theirs)."""


@pytest.mark.parametrize("name", READERS)
def test_every_reader_records_the_blake3_of_the_file_and_not_its_folder(tmp_path, name):
    if name.endswith(".sog"):
        pytest.importorskip("PIL")
    path = tmp_path / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # lossy formats say what they drop
        animus3d_io.save(random_asset(seed=3, n=300, sh_degree=0), path)
        record = animus3d_io.load(path).metadata.provenance
    assert record["source"] == name
    assert record["source_blake3"] == _b3(path)
    assert "source_sha256" not in record
    assert str(tmp_path) not in str(record)


def test_a_sequence_is_identified_by_its_manifest(tmp_path):
    folder = tmp_path / "walk"
    animus3d_io.save(random_asset(seed=1, n=20, frames=3), folder)
    record = animus3d_io.load(folder).metadata.provenance
    assert record["source"] == "walk" and record["source_blake3"] == _b3(folder / MANIFEST)


def test_without_blake3_the_record_is_sha256_under_its_own_key(tmp_path, monkeypatch):
    path = tmp_path / "a.ply"
    animus3d_io.save(random_asset(seed=0, n=8), path)
    monkeypatch.setattr(provenance, "_blake3", None)
    record = animus3d_io.load(path).metadata.provenance
    assert provenance.source_digest_key() == "source_sha256"
    assert record["source_sha256"] == _sha(path) and "source_blake3" not in record


def test_the_digest_follows_the_bytes(tmp_path):
    path = tmp_path / "a.bin"
    path.write_bytes(b"x" * (3 * provenance.HASH_CHUNK + 5))  # several chunks and a short tail
    first = provenance.file_source_digest(path)
    assert first == _b3(path)
    path.write_bytes(b"x" * (3 * provenance.HASH_CHUNK + 4) + b"y")  # one byte differs, at the end
    assert provenance.file_source_digest(path) == _b3(path) != first
    assert provenance.file_sha256(path) == _sha(path)
    path.write_bytes(b"")  # an empty file maps to nothing: still the digest of no bytes
    assert provenance.file_source_digest(path) == blake3.blake3(b"").hexdigest()


def test_a_batch_job_fingerprints_with_sha256_and_its_output_records_the_blake3(tmp_path):
    source = tmp_path / "a.ply"
    animus3d_io.save(random_asset(seed=0, n=8), source)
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
    assert result["input"]["sha256"] == _sha(source)
    assert animus3d_io.load(out).metadata.provenance["source_blake3"] == _b3(source)
