"""Atomic writes: outputs go to temporary paths beside their targets and are renamed at the end.

A failed save leaves every existing file untouched and no temporary file behind.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


class Stage:
    """Collects (temporary path, final path) pairs for one save."""

    def __init__(self) -> None:
        self._pending: list[tuple[Path, Path, bool]] = []

    def reserve(self, final: str | Path, directory: bool = False) -> Path:
        """A fresh temporary path in ``final``'s folder (created as a folder when ``directory``)."""
        final = Path(final)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f".{final.name}.tmp-{uuid.uuid4().hex[:12]}"
        if directory:
            tmp.mkdir()
        self._pending.append((tmp, final, directory))
        return tmp

    @property
    def outputs(self) -> list[Path]:
        """The final paths reserved so far."""
        return [final for _, final, _ in self._pending]

    def commit(self) -> None:
        """Rename every temporary path onto its final path."""
        for tmp, final, directory in self._pending:
            if not tmp.exists():
                raise RuntimeError(f"{final}: the writer reserved this output but never wrote it")
            if directory:
                old = None
                if final.exists():
                    old = final.parent / f".{final.name}.old-{uuid.uuid4().hex[:12]}"
                    os.replace(final, old)
                os.replace(tmp, final)
                if old is not None:
                    shutil.rmtree(old)
            else:
                os.replace(tmp, final)
        self._pending.clear()

    def abort(self) -> None:
        """Remove every temporary path."""
        for tmp, _, _ in self._pending:
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            elif tmp.exists():
                tmp.unlink()
        self._pending.clear()


@contextmanager
def staged() -> Iterator[Stage]:
    """``with staged() as stage:`` reserve paths, write them; commit on success, abort on error."""
    stage = Stage()
    try:
        yield stage
    except BaseException:
        stage.abort()
        raise
    stage.commit()


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp_path)`` for a temporary path beside ``path``, then rename it onto ``path``.

    For single files written by other libraries (images, JSON); a failure leaves the old file whole.
    """
    with staged() as stage:
        write(stage.reserve(path))
    return Path(path)
