"""validate(): every class of bad asset is reported with attribute, index and value."""

from __future__ import annotations

import re

import numpy as np
import pytest

from animus3d_io import BakedMotion, Metadata, SplatAsset, Splats, ValidationError, validate
from animus3d_io.samples import figure_splats


def _splats(n: int = 6, degree: int = 1) -> Splats:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return Splats(
        means=rng.normal(size=(n, 3)),
        quats=q,
        scales=rng.uniform(0.01, 0.1, size=(n, 3)),
        opacities=rng.uniform(0, 1, size=n),
        sh=rng.normal(size=(n, (degree + 1) ** 2, 3)),
    )


def _with(arr_name: str, index, value, n: int = 6) -> SplatAsset:
    s = _splats(n)
    arr = getattr(s, arr_name).copy()
    arr[index] = value
    return SplatAsset(s.replace(**{arr_name: arr}))


def _motion(n: int = 6, t: int = 3, **over) -> BakedMotion:
    fields = dict(times=np.arange(t) / 10.0, offsets=np.zeros((t, n, 3)))
    fields.update(over)
    return BakedMotion(**fields)


BAD_ASSETS = [
    ("nan mean", lambda: _with("means", (2, 1), np.nan), "splats.means[2]", "not finite"),
    ("inf sh", lambda: _with("sh", (4, 0, 2), np.inf), "splats.sh[4]", "not finite"),
    ("zero quaternion", lambda: _with("quats", 3, 0.0), "splats.quats[3]: value [0.0, 0.0, 0.0, 0.0]", "unit"),
    ("long quaternion", lambda: _with("quats", 1, [2.0, 0, 0, 0]), "splats.quats[1]: value [2.0", "unit"),
    ("negative sigma", lambda: _with("scales", (5, 2), -0.5), "splats.scales[5]", "σ must be ≥ 0"),
    ("opacity above one", lambda: _with("opacities", 0, 1.5), "splats.opacities[0]: value 1.5", r"\[0, 1\]"),
    ("opacity below zero", lambda: _with("opacities", 4, -0.25), "splats.opacities[4]: value -0.25", r"\[0, 1\]"),
    ("bad sh count", lambda: SplatAsset(_splats().replace(sh=np.zeros((6, 5, 3)))), "splats.sh: value 5", r"\(d\+1\)²"),
    (
        "quat shape",
        lambda: SplatAsset(_splats().replace(quats=np.zeros((6, 3)))),
        "splats.quats: value [6, 3]",
        r"shape must be \[6, 4\]",
    ),
    (
        "non increasing times",
        lambda: SplatAsset(_splats(), _motion(times=[0.0, 0.2, 0.2])),
        "motion.times[1]",
        "strictly increasing",
    ),
    (
        "offset count",
        lambda: SplatAsset(_splats(), _motion(offsets=np.zeros((3, 5, 3)))),
        "motion.offsets",
        r"shape must be \[3, 6, 3\]",
    ),
    (
        "nan offset",
        lambda: SplatAsset(_splats(), _motion(offsets=np.where(np.arange(54).reshape(3, 6, 3) == 40, np.nan, 0.0))),
        "motion.offsets[(2, 1)]",
        "not finite",
    ),
    (
        "frame opacity",
        lambda: SplatAsset(_splats(), _motion(opacities=np.full((3, 6), 2.0))),
        "motion.opacities[(0, 0)]: value 2.0",
        r"\[0, 1\]",
    ),
    (
        "colour space",
        lambda: SplatAsset(_splats(), metadata=Metadata(color_space="acescg")),
        "metadata.color_space",
        "must be one of",
    ),
    ("fps", lambda: SplatAsset(_splats(), metadata=Metadata(fps=-3)), "metadata.fps: value -3", "positive"),
]


@pytest.mark.parametrize("label,make,where,why", BAD_ASSETS, ids=[b[0] for b in BAD_ASSETS])
def test_each_bad_asset_is_located(label, make, where, why):
    asset = make()
    problems = validate(asset)
    text = "\n".join(str(p) for p in problems)
    assert problems, f"{label}: no problem reported"
    with pytest.raises(ValidationError, match=re.escape(where)) as info:
        asset.ensure_valid()
    assert any(re.search(why, str(p)) for p in info.value.problems), text


def test_count_of_repeated_problem_is_reported():
    s = _splats(10)
    op = s.opacities.copy()
    op[[3, 5, 7]] = 2.0
    (problem,) = validate(s.replace(opacities=op))
    assert (problem.index, problem.count, problem.value) == (3, 3, 2.0)


def test_valid_assets_report_nothing():
    s = figure_splats()
    motion = _motion(n=s.count, quats=np.broadcast_to(s.quats, (3, s.count, 4)))
    assert validate(SplatAsset(s)) == []
    assert validate(SplatAsset(s, motion, Metadata(fps=10))) == []


def test_float32_normalised_quaternions_pass_the_tolerance():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(10000, 4)) * 1000
    q = (q / np.linalg.norm(q, axis=1, keepdims=True)).astype(np.float16).astype(np.float32)
    s = _splats(10000).replace(quats=q)
    assert validate(s) == []


def test_an_animated_asset_of_zero_splats_is_valid_and_a_bad_time_still_found() -> None:
    """Zero splats over two frames: nothing to check per splat (this used to crash in a reshape)."""
    empty = np.zeros((2, 0, 3), np.float32)
    motion = BakedMotion(
        times=[0.0, 0.5], offsets=empty, quats=np.zeros((2, 0, 4)), scales=empty, opacities=np.zeros((2, 0))
    )
    assert validate(SplatAsset(Splats.empty(0), motion)) == []
    backwards = BakedMotion(times=[0.5, 0.0], offsets=empty)
    problems = validate(SplatAsset(Splats.empty(0), backwards))
    assert [(p.attribute, p.message) for p in problems] == [("motion.times", "times must be strictly increasing")]
