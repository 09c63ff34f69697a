"""Choosing the accelerator (``animus3d_io.accel``): the default, the environment variable and the errors. These
tests need no numba; ``tests/test_accel.py`` checks the kernels themselves."""

from __future__ import annotations

import pytest

from animus3d_io import accel
from animus3d_io.errors import AcceleratorError, MissingDependencyError


@pytest.fixture(autouse=True)
def _back_to_numpy(monkeypatch):
    monkeypatch.setattr(accel, "_chosen", None)
    monkeypatch.delenv(accel.ENV, raising=False)


def test_the_default_is_numpy_and_the_environment_can_choose(monkeypatch):
    monkeypatch.setattr(accel, "_chosen", None)
    monkeypatch.delenv(accel.ENV, raising=False)
    assert accel.accelerator() == "numpy" and accel.kernels("spz_kernel") is None
    monkeypatch.setattr(accel.importlib.util, "find_spec", lambda name: object())  # numba "installed"
    monkeypatch.setenv(accel.ENV, " Numba ")
    assert accel.accelerator() == "numba"
    monkeypatch.setenv(accel.ENV, "cuda")
    with pytest.raises(
        AcceleratorError, match=r"\$ANIMUS3D_ACCEL: accelerator 'cuda': must be one of \['numpy', 'numba'\]"
    ):
        accel.accelerator()


def test_an_unknown_name_or_a_missing_numba_is_a_clear_error(monkeypatch):
    with pytest.raises(AcceleratorError, match=r"set_accelerator: accelerator 'fast': must be one of"):
        accel.set_accelerator("fast")
    monkeypatch.setattr(accel.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(
        MissingDependencyError, match=r"needs numba, which is not installed \(pip install 'animus3d\[accel\]'\)"
    ):
        accel.set_accelerator("numba")


def test_the_environment_asking_for_a_missing_numba_is_an_error_not_numpy(monkeypatch):
    monkeypatch.setattr(accel.importlib.util, "find_spec", lambda name: None)
    monkeypatch.setenv(accel.ENV, "numba")
    with pytest.raises(MissingDependencyError, match=r"^\$ANIMUS3D_ACCEL: accelerator 'numba' needs numba"):
        accel.kernels("spz_kernel")
