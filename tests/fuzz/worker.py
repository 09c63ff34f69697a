"""A worker process that reads many inputs, and the parent's handle on it.

Starting Python and importing OpenUSD or torch costs seconds, so one worker reads input after input:
the parent writes a job (target, path, the input's file names) as a JSON line to the worker's job pipe
and reads the outcome as a JSON line from its result pipe. The worker's own stdout and stderr go to a
log file, emptied before each job, so what a dying reader printed can be read back.

The worker caps its address space (``RLIMIT_AS``) at what it uses after its imports plus
``memory_bytes``, so an allocation a hostile input asks for fails (``MemoryError`` or
``std::bad_alloc``) instead of taking the machine. A worker that dies (a signal, an exit), runs past the
time limit (killed) or hit ``MemoryError`` is restarted before the next job.

    python -m tests.fuzz.worker JOB_FD RESULT_FD MEMORY_BYTES IMPORT_FORMATS(0|1) [module:function …]
"""

from __future__ import annotations

import importlib
import json
import os
import resource
import selectors
import subprocess
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from . import outcomes

REPO = Path(__file__).resolve().parents[2]

QUIET_THREADS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
                 "PXR_WORK_THREAD_LIMIT": "1", "MALLOC_ARENA_MAX": "2", "TRANSFORMERS_VERBOSITY": "error",
                 "HF_HUB_OFFLINE": "1"}  # fmt: skip
"""One thread each (the machine is shared), and no per-thread malloc arenas eating the address space."""

START_TIMEOUT_S = 180.0


class WorkerError(RuntimeError):
    """A worker that would not start (a broken environment, not a finding)."""


# ------------------------------------------------------------------------------------------ the child
def _resolve(ref: str) -> Any:
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


def _vm_bytes() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _warm() -> None:
    """Import every format module that imports here (OpenUSD, pygltflib …), so the cap sees them loaded."""
    from animus3d_io.errors import MissingDependencyError
    from animus3d_io.registry import FORMATS

    for entry in FORMATS:
        try:
            entry.load_module()
        except MissingDependencyError:
            pass


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Call the job's target on its path and classify what happened."""
    started = time.perf_counter()
    try:
        verdict = _resolve(job["target"])(Path(job["path"]))
    except BaseException as exc:  # noqa: BLE001 - classifying every exception is the point
        record = outcomes.classify_exception(exc, job.get("names", ()))
    else:
        record = (
            outcomes.result(outcomes.VALID)
            if verdict is None
            else outcomes.result(outcomes.INVALID, message=str(verdict))
        )
    record["seconds"] = round(time.perf_counter() - started, 4)
    return record


def main(argv: Sequence[str]) -> None:
    """The worker's loop: warm up, cap memory, answer jobs until the job pipe closes."""
    job_fd, result_fd, memory, formats = int(argv[0]), int(argv[1]), int(argv[2]), argv[3] == "1"
    warnings.simplefilter("ignore")
    if formats:
        _warm()
    for ref in argv[4:]:
        _resolve(ref)()
    cap = _vm_bytes() + memory
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 1000))
    jobs = os.fdopen(job_fd, "rb")
    results = os.fdopen(result_fd, "wb", buffering=0)
    results.write(json.dumps({"ready": True, "cap": cap}).encode() + b"\n")
    for line in jobs:
        record = run_job(json.loads(line))
        try:
            results.write(json.dumps(record).encode() + b"\n")
        except MemoryError:
            os._exit(3)
        if record["outcome"] == outcomes.MEMORY:
            break  # after a MemoryError nothing is sure: the parent starts a fresh worker
    os._exit(0)  # no interpreter teardown (USD's takes long)


# ----------------------------------------------------------------------------------------- the parent
class Worker:
    """The parent's handle on one worker process (started on the first job, restarted as needed).

    Args:
        workdir: a folder of its own, for its log file.
        memory_bytes: address space allowed beyond what the worker uses after its imports.
        warm: ``module:function`` references the worker calls once after its imports (e.g. build
            the trainer), before its memory is capped.
        import_formats: import every format's module first (OpenUSD …: a second per start); off for
            targets that need none.
    """

    def __init__(self, workdir: Path, memory_bytes: int, warm: Sequence[str] = (), import_formats: bool = True) -> None:
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.log = self.workdir / "worker.log"
        self.memory_bytes = memory_bytes
        self.warm = list(warm)
        self.import_formats = import_formats
        self.proc: subprocess.Popen | None = None
        self.starts = 0
        self._jobs: Any = None
        self._results = -1
        self._buffer = b""
        self._closed = False

    def start(self) -> None:
        """Start the worker and wait until it has imported everything and capped its memory."""
        self.stop()
        job_r, job_w = os.pipe()
        res_r, res_w = os.pipe()
        env = dict(os.environ, **QUIET_THREADS, ANIMUS3D_FUZZ_WORKDIR=str(self.workdir))
        env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        command = [
            sys.executable,
            "-m",
            "tests.fuzz.worker",
            str(job_r),
            str(res_w),
            str(self.memory_bytes),
            "1" if self.import_formats else "0",
            *self.warm,
        ]
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(
                command, pass_fds=(job_r, res_w), stdin=subprocess.DEVNULL, stdout=log, stderr=log, cwd=REPO, env=env
            )
        os.close(job_r)
        os.close(res_w)
        self._jobs = os.fdopen(job_w, "wb", buffering=0)
        self._results = res_r
        self._buffer = b""
        self.starts += 1
        line = self._read_line(START_TIMEOUT_S)
        if line is None or not json.loads(line).get("ready"):
            tail = self._log_tail()
            self.stop()
            status = self.proc.returncode if self.proc else None
            raise WorkerError(f"the fuzz worker did not start (exit status {status}):\n{tail}")

    def stop(self) -> None:
        """Kill the worker, if running."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        if self._jobs is not None:
            try:
                self._jobs.close()
            except OSError:
                pass
            self._jobs = None
        if self._results >= 0:
            os.close(self._results)
            self._results = -1

    def _read_line(self, timeout: float) -> bytes | None:
        """The next line from the result pipe; None at a timeout or when the worker closed it."""
        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as sel:
            sel.register(self._results, selectors.EVENT_READ)
            while b"\n" not in self._buffer:
                left = deadline - time.monotonic()
                if left <= 0 or not sel.select(left):
                    return None
                chunk = os.read(self._results, 1 << 16)
                if not chunk:
                    self._closed = True
                    return None
                self._buffer += chunk
        line, _, self._buffer = self._buffer.partition(b"\n")
        return line

    def _log_tail(self, size: int = 4000) -> str:
        try:
            data = self.log.read_bytes()[-size:]
        except OSError:
            return ""
        return data.decode("utf-8", "replace")

    def run(self, target: str, path: Path, names: Sequence[str], timeout: float) -> dict[str, Any]:
        """The outcome record of ``target(path)`` in the worker (started or restarted as needed)."""
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        os.truncate(self.log, 0)
        job = {"target": target, "path": str(path), "names": list(names)}
        started = time.perf_counter()
        try:
            self._jobs.write(json.dumps(job).encode() + b"\n")
        except BrokenPipeError:
            self.start()
            self._jobs.write(json.dumps(job).encode() + b"\n")
        self._closed = False
        line = self._read_line(timeout)
        if line is None:
            if self._closed:  # the worker closed its end: it died (or is dying) without an answer
                try:
                    self.proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
                record = outcomes.classify_death(self.proc.returncode, self._log_tail())
            else:  # no answer in time: a runaway
                record = outcomes.result(outcomes.TIMEOUT, message=f"no answer within {timeout:g} s")
            self.stop()
            record["seconds"] = round(time.perf_counter() - started, 4)
            return record
        record = json.loads(line)
        if record["outcome"] == outcomes.MEMORY:
            self.stop()
        return record


if __name__ == "__main__":
    main(sys.argv[1:])
