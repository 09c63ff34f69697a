"""What an asset records about the file it was read from: the file's name and a digest of its bytes, never
the local path (outputs are shared; a path would leak the user's folders).

The digest is BLAKE3 (the ``blake3`` wheel, CC0-1.0 or Apache-2.0): the record is
``{"source": name, "source_blake3": hex}``. BLAKE3 hashes at about 2.7 GB/s on one core of a CPU without
SHA extensions, where SHA-256 manages 160 MB/s, so a 250 MB PLY costs 0.1 s of hashing instead of 1.5 s,
less than decoding it (``docs/formats_speed.md``). A Python without the ``blake3`` module (a DCC's bare
interpreter, say) records ``source_sha256`` instead: the key always names the algorithm, so either record
can be checked with ``b3sum`` or ``sha256sum``.

The batch ledger's fingerprints stay SHA-256 (:mod:`animus3d_io.batch.hashing`, :func:`file_sha256`): they
are stored between runs and compared with what earlier versions wrote.
"""

from __future__ import annotations

import hashlib
import importlib
from pathlib import Path
from types import ModuleType


def _import_blake3() -> ModuleType | None:
    try:
        return importlib.import_module("blake3")
    except ImportError:  # blake3 is a dependency; a bare DCC Python may still lack it
        return None


_blake3 = _import_blake3()

HASH_CHUNK = 1 << 20
"""Bytes read per update of :func:`file_sha256`."""


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of the file's bytes, read in chunks (the batch ledger's fingerprint)."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(HASH_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def source_digest_key() -> str:
    """The provenance key of the digest this Python computes: ``"source_blake3"``, or ``"source_sha256"``
    where the ``blake3`` module is missing."""
    return "source_blake3" if _blake3 is not None else "source_sha256"


def file_source_digest(path: Path) -> str:
    """Hex digest of the file's bytes under :func:`source_digest_key`'s algorithm (BLAKE3, else SHA-256)."""
    if _blake3 is None:
        return file_sha256(path)
    digest = _blake3.blake3()
    digest.update_mmap(Path(path))  # maps the file and hashes it without the GIL: no copies, no chunk loop
    return digest.hexdigest()


def source_record(path: Path, hashed: Path | None = None) -> dict[str, str]:
    """``{"source": name, "source_blake3": hex}`` for a file that was read (``source_sha256`` without blake3).

    Args:
        path: the file or folder the user named; only its name is kept.
        hashed: the file whose bytes identify it (a sequence folder's manifest); default ``path``.
    """
    return {"source": Path(path).name, source_digest_key(): file_source_digest(Path(hashed or path))}
