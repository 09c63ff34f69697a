"""What an asset records about the file it was read from: the file's name and a SHA-256 of its
bytes, never the local path (outputs are shared; a path would leak the user's folders)."""

from __future__ import annotations

import hashlib
from pathlib import Path

HASH_CHUNK = 1 << 20
"""Bytes hashed per read."""


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of the file's bytes, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(HASH_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def source_record(path: Path, hashed: Path | None = None) -> dict[str, str]:
    """``{"source": name, "source_sha256": hex}`` for a file that was read.

    Args:
        path: the file or folder the user named; only its name is kept.
        hashed: the file whose bytes identify it (a sequence folder's manifest); default ``path``.
    """
    return {"source": Path(path).name, "source_sha256": file_sha256(Path(hashed or path))}
