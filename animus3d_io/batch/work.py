"""The worker's side of a batch: :func:`run_job` runs one job payload and returns its result as plain JSON.

It is the function each Ray task and each local pool worker calls. Whatever goes wrong *inside* the job (a
malformed input, a missing file, a refused option, a bug) comes back as a ``failed`` result with the error's
text, never as an exception: only a lost worker (a process that died, a node that went away) reaches the
driver as a fault, and only those are retried. What the job prints, and the warnings it issues, go to its log
file ``DIR/logs/<job>.log`` (appended, one header line per attempt); the warnings are also returned.

Test hook: a payload with ``test_kill_after_checkpoint`` true makes the worker exit at once (``os._exit``, as
a killed process would) as soon as its animation has written its first stage-2 checkpoint, when the animation
starts afresh (not when it resumes). The driver sets it only for the job named by the environment variable
:data:`TEST_KILL_ENV`, which exists for tests of resumption and retries, not for users.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import sys
import threading
import time
import traceback
import warnings
from pathlib import Path
from typing import Any, TextIO

from ..errors import Animus3DError
from .hashing import fingerprint
from .ledger import utc_now
from .plan import checkpoint_step

TEST_KILL_ENV = "ANIMUS3D_BATCH_TEST_KILL_AFTER_CHECKPOINT"
"""Tests only: the id of an animate job whose worker exits hard after the job's first stage-2 checkpoint."""
TEST_KILL_EXIT_STATUS = 86
"""The exit status of a worker killed by the test hook."""


class _Tee(io.TextIOBase):
    """A text stream that writes to the job's log file and keeps a copy (for the error message)."""

    def __init__(self, log: TextIO) -> None:
        self.log = log
        self._parts: list[str] = []

    def write(self, text: str) -> int:
        self.log.write(text)
        self._parts.append(text)
        return len(text)

    def flush(self) -> None:
        self.log.flush()

    def captured(self) -> str:
        return "".join(self._parts)


def worker_name() -> str:
    """``host:pid`` of this process."""
    return f"{socket.gethostname()}:{os.getpid()}"


def _exit_after_first_checkpoint(run_dir: Path, log: TextIO) -> None:
    """The test hook's watcher thread: exit the process hard once a stage-2 checkpoint (step ≥ 1) exists."""
    while True:
        step = checkpoint_step(run_dir)
        if step is not None and step >= 1:
            log.write(f"animus3d batch: test hook {TEST_KILL_ENV}: exiting hard after the checkpoint at step {step}\n")
            log.flush()
            os._exit(TEST_KILL_EXIT_STATUS)
        time.sleep(0.002)


def _error_text(exc: BaseException) -> tuple[str, str]:
    """``(message, fault)``: an error's one-line text (located already for ours), and ``input`` or ``error``."""
    if isinstance(exc, Animus3DError | OSError | ValueError):
        text = str(exc) if isinstance(exc, Animus3DError | OSError) else f"{type(exc).__name__}: {exc}"
        return text, "input"
    return f"{type(exc).__name__}: {exc} (an unexpected error; the traceback is in the job's log)", "error"


def _run_op(payload: dict[str, Any], out: _Tee, result: dict[str, Any]) -> None:
    if payload["op"] == "convert":
        from .convert_job import run_convert

        run_convert(payload)
        return
    if payload["op"] != "animate":
        raise ValueError(f"job op {payload['op']!r}: must be 'convert' or 'animate'")
    from .animate_job import prepare_run_folder, run_animate

    if payload.get("test_kill_after_checkpoint"):
        run_dir = Path(payload["run_dir"])
        step, _ = prepare_run_folder(run_dir, payload["spec_sha256"])
        if step is None:
            threading.Thread(target=_exit_after_first_checkpoint, args=(run_dir, out), daemon=True).start()
    _, resumed = run_animate(payload, out)
    result["resumed_from_step"] = resumed


def run_job(payload: dict[str, Any]) -> dict[str, Any]:
    """Run one job; returns its result.

    Args:
        payload: what the driver sends (``animus3d_io.batch.driver``): ``id``, ``op``, ``input``,
            ``outputs``, ``options`` / ``prompt`` + ``config``, ``log``, ``run_dir``, ``device``,
            ``spec_sha256``, ``attempt``.

    Returns:
        ``status`` (``done`` or ``failed``), ``error`` and ``fault`` (None when done), ``input`` and
        ``outputs`` (fingerprints: sha256, bytes, mtime_ns), ``seconds``, ``worker``, ``device``,
        ``resumed_from_step``, ``warnings``.
    """
    start = time.perf_counter()
    result: dict[str, Any] = {
        "status": "failed",
        "error": None,
        "fault": None,
        "input": None,
        "outputs": {},
        "worker": worker_name(),
        "device": payload.get("config", {}).get("device", payload.get("device", "cpu")),
        "resumed_from_step": None,
        "warnings": [],
    }
    log_path = Path(payload["log"])
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "a", encoding="utf-8") as log:
        log.write(f"== {utc_now()} attempt {payload.get('attempt', 1)} of {payload['id']} on {result['worker']}\n")
        log.flush()
        out = _Tee(log)
        caught: list[warnings.WarningMessage] = []
        try:
            with (
                contextlib.redirect_stdout(out),
                contextlib.redirect_stderr(out),
                warnings.catch_warnings(record=True) as caught,
            ):
                warnings.simplefilter("always")
                source = Path(payload["input"])
                if not source.exists():
                    raise FileNotFoundError(f"{source}: no such file or folder")
                result["input"] = fingerprint(source).to_json()
                _run_op(payload, out, result)
                missing = [o["text"] for o in payload["outputs"] if not Path(o["path"]).exists()]
                if missing:
                    raise Animus3DError(f"the job ended without writing {missing}")
                for o in payload["outputs"]:
                    result["outputs"][o["text"]] = fingerprint(Path(o["path"])).to_json()
            result["status"] = "done"
        except Exception as exc:  # noqa: BLE001 - every failure of the job is its result, not the worker's
            result["error"], result["fault"] = _error_text(exc)
            log.write(f"animus3d batch: job failed: {result['error']}\n")
            if result["fault"] == "error":
                traceback.print_exc(file=log)
        for w in caught:
            text = " ".join(str(w.message).split())
            result["warnings"].append(text)
            log.write(f"warning: {text}\n")
        result["seconds"] = time.perf_counter() - start
        log.write(f"== {result['status']} in {result['seconds']:.2f} s\n")
    sys.stdout.flush()
    return result
