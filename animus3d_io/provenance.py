"""What an asset records about the file it was read from: the file's name and a SHA-256 of its
bytes, never the local path (outputs are shared; a path would leak the user's folders)."""

from __future__ import annotations

import hashlib
import os
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

HASH_CHUNK = 1 << 20
"""Bytes hashed per read."""
SETTLED_S = 2.0
"""A file whose status changed less than this many seconds before it was hashed gets no :func:`known_sha256`
entry: file times tick coarsely (milliseconds), so a write just after the hash might leave them unchanged."""

_KNOWN: dict[tuple[int | str, ...], str] = {}
_KNOWN_LOCK = threading.Lock()


def _identity(path: Path) -> tuple[int | str, ...]:
    """What identifies a file's bytes without reading them: its resolved path, device, inode, size and times.

    Any write changes the status-change time (``st_ctime_ns``), which no caller can set back.
    """
    st = os.stat(path)
    return (str(Path(path).resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def settled_identity(path: Path) -> tuple[int | str, ...] | None:
    """:func:`_identity` of ``path`` when its last change is :data:`SETTLED_S` old, else None (take it before
    hashing; compare it with one taken after)."""
    st = os.stat(path)
    if time.time_ns() - st.st_ctime_ns < SETTLED_S * 1e9:
        return None
    return _identity(path)


@contextmanager
def known_sha256(identity: tuple[int | str, ...] | None, hexdigest: str) -> Iterator[None]:
    """Within the block, :func:`file_sha256` of the file ``identity`` names returns ``hexdigest`` unread.

    For a caller that has just hashed the file itself (a batch worker fingerprints its input, then loads it):
    the reader's provenance hash then costs nothing. The entry holds only while the file's identity (path,
    inode, size, modification and status-change times) is unchanged, and only inside the block. ``None``
    (an unsettled file, see :func:`settled_identity`) adds nothing.
    """
    if identity is None:
        yield
        return
    with _KNOWN_LOCK:
        _KNOWN[identity] = hexdigest
    try:
        yield
    finally:
        with _KNOWN_LOCK:
            _KNOWN.pop(identity, None)


def file_sha256(path: Path) -> str:
    """Hex SHA-256 of the file's bytes, read in chunks (or the digest :func:`known_sha256` holds for it)."""
    if _KNOWN:
        with _KNOWN_LOCK:
            known = _KNOWN.get(_identity(path))
        if known is not None:
            return known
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
