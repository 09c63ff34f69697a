"""An opt-in accelerator for the decoders whose numpy code makes many passes: numba kernels.

``animus3d_io`` is numpy alone by default, so that it runs in a DCC's bare Python and a one-off ``load``
starts at once. Pipelines that read many large compressed PLY or SPZ files in one process can turn on
numba kernels, which decode in one fused pass on every core::

    import animus3d_io.accel
    animus3d_io.accel.set_accelerator("numba")    # or: export ANIMUS3D_ACCEL=numba

They return the same arrays as the numpy code (``tests/test_accel.py`` holds them equal: bit for bit, and
σ and the quaternions to one float32 ulp, from the libm ``exp`` and the order of a sum). The cost is
numba's import (about 0.5 s) and, the first time on a machine, compiling each kernel (about 6 s; numba
caches the machine code, so later processes load it). ``docs/formats_speed.md`` has the figures.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import threading
from types import ModuleType

from ..errors import AcceleratorError, MissingDependencyError

ENV = "ANIMUS3D_ACCEL"
"""The environment variable read when :func:`set_accelerator` was not called: ``numpy`` or ``numba``."""
NAMES = ("numpy", "numba")
"""The accelerators: ``numpy`` (the default: no kernels) and ``numba``."""

_chosen: str | None = None


def _checked(name: str, where: str) -> str:
    if name not in NAMES:
        raise AcceleratorError(f"{where}: accelerator {name!r}: must be one of {list(NAMES)}")
    if name == "numba" and importlib.util.find_spec("numba") is None:
        raise MissingDependencyError(
            f"{where}: accelerator 'numba' needs numba, which is not installed (pip install 'animus3d[accel]')"
        )
    return name


def set_accelerator(name: str) -> None:
    """Use ``name`` (``"numpy"`` or ``"numba"``) for the decoders that have kernels, in this process.

    Raises:
        AcceleratorError: another name.
        MissingDependencyError: ``"numba"`` and numba is not installed.
    """
    global _chosen
    _chosen = _checked(name, "set_accelerator")


def accelerator() -> str:
    """The accelerator in use: the one :func:`set_accelerator` chose, else ``$ANIMUS3D_ACCEL``, else ``numpy``.

    Raises:
        AcceleratorError, MissingDependencyError: ``$ANIMUS3D_ACCEL`` holds another name, or ``numba`` without numba.
    """
    if _chosen is not None:
        return _chosen
    return _checked(os.environ.get(ENV, "numpy").strip().lower() or "numpy", f"${ENV}")


def kernels(name: str) -> ModuleType | None:
    """The numba kernel module ``animus3d_io.accel.<name>`` when the accelerator is numba, else None."""
    if accelerator() != "numba":
        return None
    return importlib.import_module(f"{__name__}.{name}")


kernel_lock = threading.Lock()
"""Held around each kernel call: numba's default thread pool (workqueue) must not run two parallel kernels at
once, and a kernel already uses every core."""
