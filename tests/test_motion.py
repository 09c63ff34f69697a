"""BakedMotion: frames, sampling (lerp + slerp, as USD interpolates) and resampling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from animus3d_io import BakedMotion, Motion, Splats
from animus3d_io.field import FieldDrivenMotion, GridConfig, HeadConfig, MLPConfig, MotionField, MotionFieldConfig
from animus3d_io.motion import frame_times
from animus3d_io.quaternions import matrix_to_quat, quat_multiply, quat_to_matrix, slerp
from animus3d_io.transforms import Similarity, TransformedMotion


def _axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def test_slerp_follows_the_great_circle():
    q0 = _axis_angle([0, 0, 1], 0.0)
    q1 = _axis_angle([0, 0, 1], 1.2)
    for u in (0.0, 0.25, 0.5, 1.0):
        np.testing.assert_allclose(slerp(q0, q1, u), _axis_angle([0, 0, 1], 1.2 * u), atol=1e-6)


def test_slerp_takes_the_short_way_round():
    q0 = _axis_angle([1, 0, 0], 0.2)
    q1 = -_axis_angle([1, 0, 0], 0.6)  # same rotation as +q1
    mid = slerp(q0, q1, 0.5)
    np.testing.assert_allclose(np.abs(mid), np.abs(_axis_angle([1, 0, 0], 0.4)), atol=1e-6)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_quaternion_matrix_round_trip(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(8, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    back = matrix_to_quat(quat_to_matrix(q))
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=1)), 1.0, atol=1e-9)
    r = rng.normal(size=(8, 4))
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(q, r)), quat_to_matrix(q) @ quat_to_matrix(r), atol=1e-9)


def _canon(n=4):
    s = Splats.empty(n)
    return s.replace(means=np.arange(3 * n, dtype=np.float32).reshape(n, 3))


def test_frame_and_sample_between_frames():
    c = _canon()
    qz = np.stack([_axis_angle([0, 0, 1], a) for a in (0.0, 1.0)])
    m = BakedMotion(
        times=[0.0, 0.5],
        offsets=np.stack([np.zeros((4, 3)), np.ones((4, 3))]),
        quats=np.repeat(qz[:, None], 4, axis=1),
        opacities=np.stack([np.full(4, 0.2), np.full(4, 0.6)]),
    )
    np.testing.assert_allclose(m.frame_splats(1, c).means, c.means + 1)
    mid = m.sample(0.25, c)
    np.testing.assert_allclose(mid.means, c.means + 0.5, atol=1e-6)
    np.testing.assert_allclose(mid.quats[0], _axis_angle([0, 0, 1], 0.5), atol=1e-6)
    np.testing.assert_allclose(mid.opacities, 0.4, atol=1e-6)
    # outside the range the end frames are held
    np.testing.assert_allclose(m.sample(-3, c).means, c.means)
    np.testing.assert_allclose(m.sample(9, c).means, c.means + 1)
    with pytest.raises(IndexError, match="frame 2: the motion has 2 frames"):
        m.frame_splats(2, c)


def test_resample_keeps_linear_motion_exact():
    c = _canon(3)
    times = np.array([0.0, 0.4, 1.0])
    velocity = np.array([1.0, -2.0, 0.5])
    m = BakedMotion(times=times, offsets=times[:, None, None] * velocity[None, None, :] * np.ones((1, 3, 1)))
    r = m.resample(10, c)
    np.testing.assert_allclose(r.times, np.arange(11) / 10)
    np.testing.assert_allclose(r.offsets, r.times[:, None, None] * velocity * np.ones((1, 3, 1)), atol=1e-6)
    assert r.quats is None and r.scales is None


def test_the_end_of_the_range_is_a_frame_only_when_it_falls_on_the_grid():
    """Documented in docs/motion_field.md ("Where a bake ends"): no frame is added or stretched."""
    at8 = frame_times((0.0, 0.625), 8)
    np.testing.assert_allclose(at8, np.arange(6) / 8)
    assert at8[-1] == 0.625
    at60 = frame_times((0.0, 0.625), 60)
    assert len(at60) == 38 and at60[-1] == pytest.approx(37 / 60) and at60[-1] < 0.625
    near = frame_times((0.0, 0.625 + 5e-10), 8)  # within 1e-9 s of a grid point: still the end
    assert len(near) == 6


def test_frame_times_include_the_end():
    np.testing.assert_allclose(frame_times((0.0, 1.0), 30), np.arange(31) / 30)
    assert len(frame_times((0.0, 0.99), 10)) == 10
    with pytest.raises(ValueError, match="fps 0"):
        BakedMotion(times=[0, 1], offsets=np.zeros((2, 1, 3))).resample(0, Splats.empty(1))


def _kinds(baked: BakedMotion, field: FieldDrivenMotion, wrapped: TransformedMotion) -> list[Motion]:
    """Every kind of motion as a :class:`Motion`: ``python -m mypy tests/test_motion.py`` rejects this
    if one of them no longer conforms to the protocol."""
    return [baked, field, wrapped]


def _zero_field() -> MotionField:
    """A tiny field (dpos only) whose arrays are all zero."""
    config = MotionFieldConfig(
        bounds_min=(-1.0, -1.0, -1.0),
        bounds_max=(1.0, 1.0, 1.0),
        time_range=(0.0, 1.0),
        grid=GridConfig(resolution=(2, 2, 2, 2), multires=(1,), features=2),
        mlp=MLPConfig(trunk_width=4, trunk_depth=1, head_width=4, head_depth=1),
        heads=(HeadConfig("dpos"),),
    )
    return MotionField(config, {k: np.zeros(s, np.float32) for k, s in config.array_shapes().items()})


def test_every_kind_of_motion_is_a_motion():
    c = _canon()
    baked = BakedMotion(times=[0.0, 1.0], offsets=np.zeros((2, c.count, 3)))
    field = FieldDrivenMotion(_zero_field())
    wrapped = TransformedMotion(field, Similarity(rotation=np.diag([1.0, -1.0, -1.0])))
    for motion in _kinds(baked, field, wrapped):
        assert isinstance(motion, Motion)
    assert [m.kind for m in _kinds(baked, field, wrapped)] == ["baked", "field", "field"]


def test_old_names_still_work_for_one_release_with_a_deprecation_warning() -> None:
    """One word, one meaning (issue 11): the renamed public names keep their old spelling, warning."""
    import animus3d_io.field as field_pkg
    from animus3d_io import SplatAsset
    from animus3d_io.field import FieldDrivenMotion, times_for_bake

    canonical = Splats.empty(2)
    baked = BakedMotion(times=np.array([0.0, 0.5]), offsets=np.ones((2, 2, 3), np.float32))
    with pytest.warns(DeprecationWarning, match="use frame_splats"):
        old = baked.frame(1, canonical)
    np.testing.assert_array_equal(old.means, baked.frame_splats(1, canonical).means)
    with pytest.warns(DeprecationWarning, match="use ensure_valid"):
        SplatAsset(canonical, baked).validate()
    with pytest.warns(DeprecationWarning, match="use FieldDrivenMotion"):
        assert field_pkg.FieldMotion is FieldDrivenMotion
    field_asset = SplatAsset(canonical, FieldDrivenMotion(_zero_field()))
    with pytest.warns(DeprecationWarning, match="use times_for_bake"):
        old_times = field_pkg.bake_times(field_asset, fps=4.0)
    np.testing.assert_array_equal(old_times, times_for_bake(field_asset, fps=4.0))
