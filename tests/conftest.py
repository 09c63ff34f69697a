"""Shared pytest fixtures: random assets, and the third-party fixture files in ../shared."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

# Under pytest-xdist (pyproject's addopts) the workers share the cores: one OpenMP/BLAS thread each,
# set before torch or numpy's BLAS start their pools and inherited by the commands tests run.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _threads in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_threads, "1")

import numpy as np  # noqa: E402
import pytest
from hypothesis import settings

from tests.strategies import random_asset

# Tests never touch the network: every Hugging Face lookup is answered from local files only.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
os.environ.setdefault("DIFFUSERS_VERBOSITY", "error")


# CI explores the same examples every run (a failure there is reproducible); locally they vary.
settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
settings.register_profile("dev", deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

THIRD_PARTY = Path(__file__).resolve().parents[2] / "shared/fixtures/third_party"
"""Real files written by other software (see its README); absent outside the workspace."""


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded numpy generator."""
    return np.random.default_rng(0)


@pytest.fixture
def make_asset() -> Callable[..., object]:
    """``make_asset(seed=0, n=16, sh_degree=1, frames=0, extras=False)`` → a random SplatAsset."""
    return random_asset


def third_party_file(name: str) -> Path:
    """Path of a third-party fixture, or skip the test with the reason when it is absent."""
    path = THIRD_PARTY / name
    if not path.exists():
        pytest.skip(f"third-party fixture {path} is absent (it lives in the shared workspace folder)")
    return path


@pytest.fixture
def donut_ply() -> Path:
    """The Mip-Splatting donut: 45,624 splats, SH degree 0, no normals, binary little-endian."""
    return third_party_file("donut_mipsplatting_sh0.ply")
