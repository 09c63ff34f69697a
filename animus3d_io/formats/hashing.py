"""The source record of a file being read (its name and digest), hashed in a second thread meanwhile.

Every reader records ``{"source": name, "source_blake3": hex}`` (:func:`animus3d_io.provenance.source_record`).
The readers start the hash in a thread as soon as the file's header has been checked and collect it when the
splats are decoded: ``blake3`` and ``hashlib`` release the GIL while they hash, so on two cores or more the
hash costs no time beyond the longer of the two. The record is the same as computing it afterwards.

A read that fails after the hash started leaves the thread to finish hashing on its own (its result is
dropped); it holds the file open until then.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from threading import Lock

from ..provenance import source_record

_POOL: ThreadPoolExecutor | None = None
_POOL_LOCK = Lock()
WORKERS = 2
"""Files hashed at once (more concurrent reads queue)."""


def _pool() -> ThreadPoolExecutor:
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(WORKERS, thread_name_prefix="animus3d-hash")
        return _POOL


def source_record_later(path: Path, hashed: Path | None = None) -> Future[dict[str, str]]:
    """``source_record(path, hashed)`` started in a worker thread; ``.result()`` gives it (or raises its error)."""
    return _pool().submit(source_record, Path(path), None if hashed is None else Path(hashed))
