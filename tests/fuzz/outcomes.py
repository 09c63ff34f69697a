"""What became of one input: the outcome classes, and the classifier of exceptions and dead workers.

- ``valid``: the reader returned, and the asset passes :func:`animus3d_io.validate` (no error);
- ``our-error``: the reader raised one of our errors (:class:`animus3d_io.errors.Animus3DError`) whose
  message is not empty and names the input (one of its file or folder names);
- ``unlocated-error``: one of our errors, but empty or naming no file of the input;
- ``invalid``: the reader returned an asset that fails validation (a reader must refuse it instead);
- ``raw-exception``: any other exception (its type, message and traceback are kept);
- ``crash``: the worker died of a signal or exited while reading;
- ``timeout``: no answer within the time limit (the worker is killed);
- ``memory``: ``MemoryError``, or the worker died at its address-space cap (``std::bad_alloc`` …).

Only ``valid`` and ``our-error`` are acceptable (:data:`OK`); every other input is a finding.
"""

from __future__ import annotations

import re
import signal
import traceback
from collections.abc import Iterable
from typing import Any

VALID = "valid"
OUR_ERROR = "our-error"
UNLOCATED = "unlocated-error"
INVALID = "invalid"
RAW = "raw-exception"
CRASH = "crash"
TIMEOUT = "timeout"
MEMORY = "memory"

OUTCOMES = (VALID, OUR_ERROR, UNLOCATED, INVALID, RAW, CRASH, TIMEOUT, MEMORY)
"""Every class, in the order reports list them."""

OK = frozenset({VALID, OUR_ERROR})
"""The classes that are not findings."""

MEMORY_SIGNS = ("std::bad_alloc", "MemoryError", "Cannot allocate memory", "out of memory", "Out of memory")
"""Text in a dead worker's stderr that says it died at its memory cap, not of a bug."""

MESSAGE_LIMIT = 2000
TRACEBACK_LIMIT = 8000


def result(outcome: str, **details: Any) -> dict[str, Any]:
    """An outcome record: ``{"outcome": …}`` plus ``type``, ``message``, ``traceback`` … when known."""
    return {"outcome": outcome, **{k: v for k, v in details.items() if v is not None}}


def names_input(message: str, names: Iterable[str]) -> bool:
    """True when ``message`` mentions one of ``names`` (the input's file and folder names)."""
    return any(name and name in message for name in names)


def classify_exception(exc: BaseException, names: Iterable[str]) -> dict[str, Any]:
    """The outcome of a reader that raised ``exc`` on an input whose file and folder names are ``names``."""
    from animus3d_io.errors import Animus3DError

    message = str(exc)
    kind = f"{type(exc).__module__}.{type(exc).__qualname__}".removeprefix("builtins.")
    if isinstance(exc, MemoryError):
        return result(MEMORY, type=kind, message=message[:MESSAGE_LIMIT])
    tb = "".join(traceback.format_exception(exc))[-TRACEBACK_LIMIT:]
    if isinstance(exc, Animus3DError):
        if not message.strip():
            return result(UNLOCATED, type=kind, message="(empty message)", traceback=tb)
        if not names_input(message, names):
            return result(UNLOCATED, type=kind, message=message[:MESSAGE_LIMIT], traceback=tb)
        return result(OUR_ERROR, type=kind, message=message[:MESSAGE_LIMIT])
    return result(RAW, type=kind, message=message[:MESSAGE_LIMIT], traceback=tb)


def classify_death(returncode: int | None, stderr_tail: str) -> dict[str, Any]:
    """The outcome of a worker that died (exit status ``returncode``, negative for a signal) while reading."""
    if any(sign in stderr_tail for sign in MEMORY_SIGNS):
        return result(
            MEMORY, message=f"died at the memory cap (exit status {returncode})", stderr=stderr_tail[-MESSAGE_LIMIT:]
        )
    if returncode is not None and returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return result(CRASH, type=name, message=f"killed by {name}", stderr=stderr_tail[-MESSAGE_LIMIT:])
    return result(
        CRASH,
        type="exit",
        message=f"exited with status {returncode} without an answer",
        stderr=stderr_tail[-MESSAGE_LIMIT:],
    )


_FRAME = re.compile(r'File "([^"]+)", line (\d+), in (\S+)')


def signature(kind: str, record: dict[str, Any]) -> str:
    """What groups findings that are probably one bug: kind, outcome, exception type and the raising line."""
    frames = _FRAME.findall(record.get("traceback", ""))
    where = ""
    if frames:
        path, line, func = frames[-1]
        where = f" at {path.rsplit('/', 1)[-1]}:{line} {func}"
    return f"{kind} {record['outcome']} {record.get('type', '')}{where}".strip()
