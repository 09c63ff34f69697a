"""Atomic, durable writes: outputs go to temporary paths beside their targets and are renamed at the end.

A failed save leaves every existing file untouched and no temporary file behind, and raises
:class:`SaveError`, which names the target the caller asked for.

Durability: before a temporary file (or every file of a temporary folder) is renamed onto its
target it is flushed to the disk with ``os.fsync``, and after the rename the target's folder is
fsynced too, so a power loss leaves either the old file or the new one under the target's name,
never an empty or half-written one.

Temporary names: ``.<target name>.tmp-<host>-<pid>-<token>`` (and ``.<target name>.old-…`` for a
folder being replaced). A save killed before it could clean up (SIGKILL, power loss) leaves such
paths behind; the next save of the same target removes those whose process is no longer alive on
this host (see :func:`remove_stale`). A temporary path of a live process (a concurrent save), of
another host, or in any other naming scheme is never touched.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import socket
import uuid
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import Animus3DError

KINDS = ("tmp", "old")
"""``tmp``: a temporary output or scratch folder; ``old``: a replaced folder awaiting removal."""

_UNSUPPORTED_SYNC = {
    errno.EINVAL,
    errno.EBADF,
    errno.EISDIR,
    errno.EACCES,
    errno.EPERM,
    getattr(errno, "ENOTSUP", errno.EINVAL),
    getattr(errno, "EOPNOTSUPP", errno.EINVAL),
}
"""fsync errors that mean "this file system (or this platform) cannot sync a folder"; not a failure."""


class SaveError(Animus3DError, OSError):
    """A save failed: its message starts with the target's path, not only the hidden temporary one.

    Attributes:
        target: the path the caller asked to write.
        errno: the underlying ``errno`` (e.g. ``errno.ENOSPC``) when known, else None.
    """

    def __init__(self, target: str | Path, reason: str, *, code: int | None = None) -> None:
        super().__init__(f"{target}: {reason}")
        self.target = Path(target)
        self.errno = code


def host_tag() -> str:
    """This machine's name as it appears in temporary names (characters other than ``[A-Za-z0-9._]`` → ``_``)."""
    name = re.sub(r"[^A-Za-z0-9._]", "_", socket.gethostname())[:64]
    return name or "host"


def temp_path(final: str | Path, kind: str = "tmp", pid: int | None = None) -> Path:
    """A fresh temporary path beside ``final``: ``.<name>.<kind>-<host>-<pid>-<12 hex digits>``."""
    if kind not in KINDS:
        raise ValueError(f"temporary path kind {kind!r}: must be one of {list(KINDS)}")
    final = Path(final)
    pid = os.getpid() if pid is None else int(pid)
    return final.parent / f".{final.name}.{kind}-{host_tag()}-{pid}-{uuid.uuid4().hex[:12]}"


def parse_temp_name(name: str, final_name: str) -> tuple[str, str, int] | None:
    """``(kind, host, pid)`` of a temporary name made by :func:`temp_path` for ``final_name``, else None."""
    for kind in KINDS:
        prefix = f".{final_name}.{kind}-"
        if name.startswith(prefix):
            parts = name[len(prefix) :].rsplit("-", 2)
            if len(parts) == 3 and parts[1].isdigit() and re.fullmatch(r"[0-9a-f]{12}", parts[2]):
                host, pid = parts[0], int(parts[1])
                if host and pid > 0:
                    return kind, host, pid
    return None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (True when that cannot be told, to stay safe)."""
    if os.name == "nt":  # os.kill would terminate the process there
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, owned by someone else
        return True
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink()


def remove_stale(final: str | Path) -> list[Path]:
    """Clean up after saves of ``final`` that were killed: returns the temporary paths removed.

    Removes ``final``'s temporary files and folders whose host is this machine and whose process
    is no longer alive. A stale ``.old`` folder (a folder target renamed away just before the kill)
    is put back as ``final`` when ``final`` is missing, and removed otherwise. Failures to remove
    are warnings: they never fail the save that found them.
    """
    final = Path(final)
    try:
        entries = list(os.scandir(final.parent))
    except OSError:
        return []
    here = host_tag()
    stale = []
    for entry in entries:
        parsed = parse_temp_name(entry.name, final.name)
        if parsed is not None and parsed[1] == here and not pid_alive(parsed[2]):
            stale.append((parsed[0], Path(entry.path)))
    removed = []
    for kind, path in sorted(stale, key=lambda item: item[0] != "old"):  # restore before removing
        try:
            if kind == "old" and not os.path.lexists(final):
                os.replace(path, final)
                continue
            _remove(path)
            removed.append(path)
        except FileNotFoundError:  # another save cleaned it up first
            continue
        except OSError as exc:
            warnings.warn(f"{final}: could not remove {path.name}, left by a killed save ({exc})", stacklevel=3)
    return removed


def _sync_path(path: Path) -> None:
    """fsync a file, or every file of a folder and the folder itself (bottom-up)."""
    if path.is_dir():
        for root, _dirs, files in os.walk(path, topdown=False):
            for name in files:
                _sync_file(Path(root) / name)
            _sync_dir(Path(root))
    else:
        _sync_file(path)


def _sync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDWR if os.name == "nt" else os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sync_dir(path: Path) -> None:
    """fsync a folder (its entries: names created or renamed in it); a no-op where unsupported."""
    if os.name == "nt":
        return
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError as exc:
        if exc.errno in _UNSUPPORTED_SYNC:
            return
        raise
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in _UNSUPPORTED_SYNC:
            raise
    finally:
        os.close(fd)


class Stage:
    """Collects (temporary path, final path) pairs for one save, and scratch folders to remove.

    Args:
        target: the path the caller asked to write, named by every :class:`SaveError` (default:
            the first path reserved).
    """

    def __init__(self, target: str | Path | None = None) -> None:
        self.target = None if target is None else Path(target)
        self._pending: list[tuple[Path, Path, bool]] = []
        self._scratch: list[Path] = []
        self._swept: set[Path] = set()

    def _prepare(self, final: Path) -> None:
        final.parent.mkdir(parents=True, exist_ok=True)
        if final not in self._swept:
            self._swept.add(final)
            remove_stale(final)

    def reserve(self, final: str | Path, directory: bool = False) -> Path:
        """A fresh temporary path in ``final``'s folder (created as a folder when ``directory``).

        Temporary paths left beside ``final`` by killed saves are removed first (see
        :func:`remove_stale`).
        """
        final = Path(final)
        self._prepare(final)
        tmp = temp_path(final)
        if directory:
            tmp.mkdir()
        self._pending.append((tmp, final, directory))
        return tmp

    def scratch(self, final: str | Path) -> Path:
        """A new empty folder beside ``final`` for intermediate files; removed on commit and on abort.

        For writers whose library writes intermediate files (or its own temporary files) next to
        what it writes: kept beside the target, never in the system temp folder, so that a killed
        save leaves nothing that the next save of ``final`` cannot recognise and remove.
        """
        final = Path(final)
        self._prepare(final)
        folder = temp_path(final)
        folder.mkdir()
        self._scratch.append(folder)
        return folder

    @property
    def outputs(self) -> list[Path]:
        """The final paths reserved so far."""
        return [final for _, final, _ in self._pending]

    def error(self, exc: OSError) -> SaveError:
        """``exc`` as a :class:`SaveError` naming the target (``exc`` itself when it already is one)."""
        if isinstance(exc, SaveError):
            return exc
        target = self.target or (self._pending[0][1] if self._pending else Path(getattr(exc, "filename", "") or "?"))
        return SaveError(target, f"could not save ({exc}); nothing was replaced", code=exc.errno)

    def commit(self) -> None:
        """Flush every temporary path to the disk, rename it onto its final path, sync the folders.

        Raises:
            SaveError: a temporary path is missing or cannot be synced (nothing is replaced), or a
                rename fails (the message lists the outputs already replaced).
        """
        try:
            for tmp, final, _ in self._pending:
                if not tmp.exists():
                    raise SaveError(final, "the writer reserved this output but never wrote it")
                _sync_path(tmp)
        except SaveError:
            self.abort()
            raise
        except OSError as exc:
            self.abort()
            raise self.error(exc) from exc
        done: list[Path] = []
        olds: list[tuple[Path, Path]] = []
        try:
            for tmp, final, directory in self._pending:
                if directory and final.exists():
                    old = temp_path(final, "old")
                    os.replace(final, old)
                    olds.append((old, final))
                os.replace(tmp, final)
                done.append(final)
            for folder in dict.fromkeys(final.parent for _, final, _ in self._pending):
                _sync_dir(folder)
        except OSError as exc:
            for old, final in olds:
                if os.path.lexists(final):  # replaced: the old folder goes as on success
                    shutil.rmtree(old, ignore_errors=True)
                else:  # renamed away, but its replacement did not arrive: put it back
                    with contextlib.suppress(OSError):  # else the next save of final puts it back
                        os.replace(old, final)
            self.abort()
            replaced = ", ".join(str(p) for p in done) or "none"
            target = self.target or (self._pending[0][1] if self._pending else Path("?"))
            raise SaveError(
                target, f"could not save ({exc}); outputs already replaced: {replaced}", code=exc.errno
            ) from exc
        for old, _ in olds:
            shutil.rmtree(old, ignore_errors=True)
        self._remove_scratch()
        self._pending.clear()

    def abort(self) -> None:
        """Remove every temporary path and scratch folder."""
        for tmp, _, _ in self._pending:
            try:
                if tmp.is_dir():
                    shutil.rmtree(tmp, ignore_errors=True)
                elif os.path.lexists(tmp):
                    tmp.unlink()
            except OSError as exc:
                warnings.warn(f"could not remove the temporary {tmp} ({exc})", stacklevel=3)
        self._remove_scratch()
        self._pending.clear()

    def _remove_scratch(self) -> None:
        for folder in self._scratch:
            shutil.rmtree(folder, ignore_errors=True)
        self._scratch.clear()


@contextmanager
def staged(target: str | Path | None = None) -> Iterator[Stage]:
    """``with staged(path) as stage:`` reserve paths, write them; commit on success, abort on error.

    Args:
        target: the path the caller asked to write, named by the :class:`SaveError` that replaces
            any ``OSError`` of the writer (default: the first path reserved).

    Raises:
        SaveError: writing, syncing or renaming failed; existing files are left as they were.
    """
    stage = Stage(target)
    try:
        yield stage
    except SaveError:
        stage.abort()
        raise
    except OSError as exc:
        stage.abort()
        raise stage.error(exc) from exc
    except BaseException:
        stage.abort()
        raise
    stage.commit()


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Call ``write(tmp_path)`` for a temporary path beside ``path``, then rename it onto ``path``.

    For single files written by other libraries (images, JSON); a failure leaves the old file whole.
    """
    with staged(path) as stage:
        write(stage.reserve(path))
    return Path(path)
