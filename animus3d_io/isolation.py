"""Run a parser that may crash (OpenUSD's) in a child process, so that a crash becomes a located error.

A segmentation fault inside a C++ parser kills the whole Python process: no ``except`` sees it and
the user gets a core dump instead of a message. :func:`run_isolated` calls the function in a child
process and hands back what it returns, what it raises (same type, message and attributes) and the
warnings it issued; a child killed by a signal becomes :class:`ParserCrashed`, e.g.
``USD parser crashed (signal 11, SIGSEGV) reading walk.usdz``.

The result travels as a pickle whose arrays are out of band (protocol 5): the child writes their bytes
once into a scratch file in ``/dev/shm`` (memory), and the parent maps that file, so every array is a
copy-on-write view of it, never copied through a pipe or unpickled into new memory.

The child is forked when that is safe, which costs milliseconds plus moving the result back: on
POSIX, while no module that starts native threads at import (``pxr``, whose TBB workers a fork
would strand) is loaded. ``animus3d info``, ``validate`` and ``convert`` read USD this way before
importing ``pxr`` themselves. Otherwise the child is a fresh interpreter that imports what it needs
(about a second for ``pxr``). ``bench/usd_isolation.py`` measures both against a plain read.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import tempfile
import traceback
import warnings
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from .errors import FormatError

T = TypeVar("T")

FORK_UNSAFE_MODULES = ("pxr",)
"""Modules whose import starts native threads; while one is loaded the child is spawned, not forked."""

CRASH_PRONE_FORMATS: dict[str, str] = {"usd": "USD parser"}
"""Formats (by name in :data:`animus3d_io.registry.FORMATS`) whose parser is native code that a hostile
file can crash, and who parses them (for the message); the CLI reads these through :func:`contain`."""


class ParserCrashed(FormatError):
    """A parser died in its child process (a signal, or an exit without a result); nothing was read.

    Attributes:
        signal: the signal number that killed the child, or None.
        exitcode: the child's exit status (negative for a signal), or None.
    """

    def __init__(self, what: str, path: str | Path, exitcode: int | None) -> None:
        self.signal = -exitcode if exitcode is not None and exitcode < 0 else None
        self.exitcode = exitcode
        if self.signal is not None:
            try:
                name = f", {signal.Signals(self.signal).name}"
            except ValueError:
                name = ""
            message = (
                f"{what} crashed (signal {self.signal}{name}) reading {path}; the file is corrupt or hostile, "
                "and nothing was read"
            )
        else:
            message = (
                f"{what} exited with status {exitcode} before returning a result, reading {path} (its own "
                "messages are above); nothing was read"
            )
        super().__init__(message)
        self.path = str(path)


def fork_is_safe() -> bool:
    """True when a forked child would be sound: POSIX fork (not macOS) and no fork-unsafe module loaded."""
    if sys.platform in ("win32", "darwin") or "fork" not in multiprocessing.get_all_start_methods():
        return False
    return not any(name in sys.modules for name in FORK_UNSAFE_MODULES)


def run_isolated(
    func: Callable[..., T],
    args: Sequence[Any] = (),
    kwargs: Mapping[str, Any] | None = None,
    *,
    source: str | Path,
    what: str = "USD parser",
) -> T:
    """``func(*args, **kwargs)`` in a child process; its result, its exception or a located crash.

    Args:
        func: a module-level function (a spawned child imports it by name); its arguments and
            result must pickle.
        args: positional arguments.
        kwargs: keyword arguments.
        source: the file being read, named by a crash.
        what: who is reading, named by a crash (``"USD parser"``).

    Returns:
        What ``func`` returned. Warnings it issued are issued again here, with their category.

    Raises:
        ParserCrashed: the child was killed by a signal (SIGSEGV, SIGABRT, SIGKILL from the kernel
            out of memory …) or exited without a result.
        Exception: whatever ``func`` raised, rebuilt with its type, message and attributes.
    """
    fd, scratch = tempfile.mkstemp(
        prefix="animus3d-isolated-", suffix=".bin", dir="/dev/shm" if os.path.isdir("/dev/shm") else None
    )
    os.close(fd)
    try:
        run = _forked if fork_is_safe() else _spawned
        data, exitcode = run(scratch, func, tuple(args), dict(kwargs or {}), what)
        if data is None:
            raise ParserCrashed(what, source, exitcode)
        kind, payload, caught = pickle.loads(data)
        if kind == "ok":
            result: T = _load_result(scratch, *payload)
    finally:
        os.unlink(scratch)  # the result's arrays map it: their memory stays valid
    for message, category in caught:
        warnings.warn(message, category, stacklevel=2)
    if kind == "ok":
        return result
    raise _rebuild(*payload)


def _forked(
    scratch: str, func: Callable[..., Any], args: tuple, kwargs: dict, what: str
) -> tuple[bytes | None, int | None]:
    """``(outcome bytes or None, exit code)`` of ``func`` in a forked child."""
    ctx = multiprocessing.get_context("fork")
    receiver, sender = ctx.Pipe(duplex=False)
    child = ctx.Process(
        target=_fork_main, args=(sender, scratch, func, args, kwargs), daemon=True, name=f"animus3d isolated {what}"
    )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # Python ≥ 3.12 warns of forking with threads
            child.start()
        sender.close()
        try:
            data: bytes | None = receiver.recv_bytes()
        except EOFError:  # the child died before sending anything
            data = None
        child.join()
    finally:
        receiver.close()
        if child.is_alive():  # interrupted while waiting (Ctrl-C): do not leave the parser running
            child.terminate()
            child.join()
    return data, child.exitcode


def _fork_main(sender: Any, scratch: str, func: Callable[..., Any], args: tuple, kwargs: dict) -> None:
    sender.send_bytes(_outcome(scratch, func, args, kwargs))
    sender.close()


def _spawned(
    scratch: str, func: Callable[..., Any], args: tuple, kwargs: dict, what: str
) -> tuple[bytes | None, int | None]:
    """``(outcome bytes or None, exit code)`` of ``func`` in a fresh interpreter.

    Not ``multiprocessing``'s spawn, which imports the caller's ``__main__`` again (and runs a script
    without a ``__name__`` guard twice): the child imports only this module and ``func``'s.
    """
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p and os.path.isdir(p)))
    job = pickle.dumps((scratch, func, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL)
    command = [sys.executable, "-c", "from animus3d_io.isolation import spawned_main; spawned_main()"]
    with subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env) as child:
        try:
            data, _ = child.communicate(job)
        except BaseException:  # interrupted while waiting (Ctrl-C): do not leave the parser running
            child.kill()
            raise
    return (data if child.returncode == 0 and data else None), child.returncode


def spawned_main() -> None:
    """The body of a spawned child: the job from stdin, the outcome to stdout (stray prints go to stderr)."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    scratch, func, args, kwargs = pickle.load(sys.stdin.buffer)
    out.write(_outcome(scratch, func, args, kwargs))
    out.flush()
    os._exit(0)  # no interpreter teardown: USD's takes long, and nothing is left to flush


def contain(format_name: str, source: str | Path, func: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``func(*args, **kwargs)``, in a child process (:func:`run_isolated`) when ``format_name`` is crash-prone.

    What ``animus3d info``, ``validate`` and ``convert`` call to read a file, so that no file can
    crash the command: a crash becomes :class:`ParserCrashed`, a one-line located error.
    """
    what = CRASH_PRONE_FORMATS.get(format_name)
    if what is None:
        return func(*args, **kwargs)
    return run_isolated(func, args, kwargs, source=source, what=what)


def _outcome(scratch: str, func: Callable[..., Any], args: tuple, kwargs: dict) -> bytes:
    """In the child: call, and pickle ``(kind, payload, warnings)`` (a result's arrays go to ``scratch``)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            outcome: tuple[str, Any] = ("ok", _store_result(func(*args, **kwargs), scratch))
        except BaseException as exc:  # noqa: BLE001 - everything goes back to the parent, which re-raises it
            outcome = ("raise", _portable(exc))
    notes = [(str(w.message), w.category) for w in caught]
    try:
        data = pickle.dumps((*outcome, notes), protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        failure = FormatError(f"the isolated reader's result cannot be sent back ({type(exc).__name__}: {exc})")
        data = pickle.dumps(("raise", _portable(failure), notes))
    return data


_ALIGN = 64


def _store_result(result: Any, scratch: str) -> tuple[bytes, list[tuple[int, int]]]:
    """``(pickle, [(offset, size)])``: the result pickled with its buffers (numpy arrays) written to ``scratch``."""
    buffers: list[pickle.PickleBuffer] = []
    try:
        header = pickle.dumps(result, protocol=5, buffer_callback=buffers.append)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise FormatError(f"the isolated reader's result cannot be sent back ({type(exc).__name__}: {exc})") from exc
    spans = []
    with open(scratch, "wb") as fh:
        for buffer in buffers:
            raw = buffer.raw()
            fh.write(bytes(-fh.tell() % _ALIGN))
            spans.append((fh.tell(), raw.nbytes))
            fh.write(raw)
    return header, spans


def _load_result(scratch: str, header: bytes, spans: list[tuple[int, int]]) -> Any:
    """The result again, its arrays copy-on-write views of the mapped scratch file (no copy)."""
    if not any(size for _, size in spans):
        return pickle.loads(header, buffers=[bytearray() for _ in spans])
    with open(scratch, "rb") as fh:
        mapped = memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_COPY))
    return pickle.loads(header, buffers=[mapped[offset : offset + size] for offset, size in spans])


def _portable(exc: BaseException) -> tuple[type[BaseException], tuple[Any, ...], dict[str, Any], str]:
    """``(type, args, attributes, traceback text)`` of an exception, or a FormatError's when those do not pickle."""
    text = "".join(traceback.format_exception(exc))
    state: tuple[type[BaseException], tuple[Any, ...], dict[str, Any]] = (
        type(exc),
        exc.args,
        dict(getattr(exc, "__dict__", {})),
    )
    try:
        pickle.dumps(state)
    except (pickle.PicklingError, TypeError, AttributeError):
        state = (FormatError, (f"{type(exc).__name__}: {exc}",), {})
    return (*state, text)


def _rebuild(cls: type[BaseException], args: tuple[Any, ...], state: dict[str, Any], text: str) -> BaseException:
    """The exception again: its class called with its args when that works, else built without ``__init__``."""
    try:
        exc = cls(*args)
    except TypeError:  # a constructor with required keywords (OptionError …)
        exc = cls.__new__(cls)
        exc.args = args
    exc.__dict__.update(state)
    if hasattr(exc, "add_note"):
        exc.add_note(f"raised in the isolated child process:\n{text.rstrip()}")
    return exc
