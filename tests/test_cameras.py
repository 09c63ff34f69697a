"""Orbit cameras frame the normalised object, respect its up axis, and normalisation inverts."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from animus3d_io.motion import BakedMotion  # noqa: E402
from animus3d_io.samples import figure_splats  # noqa: E402
from animus3d_io.splats import Splats  # noqa: E402
from animus3d_train.cameras import OrbitCameraConfig, evaluation_orbit, orbit_cameras, sample_orbit  # noqa: E402
from animus3d_train.render import Cameras  # noqa: E402
from animus3d_train.unit_box import NormalizeTransform, frame_up_and_front, normalize_to_unit_box  # noqa: E402


def _project(cams: Cameras, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[B, M, 2]`` pixel coordinates and ``[B, M]`` depths of world points ``[M, 3]``."""
    v = cams.viewmats.double().numpy()
    k = cams.Ks.double().numpy()
    pc = np.einsum("bij,mj->bmi", v[:, :3, :3], points) + v[:, None, :3, 3]
    uv = np.einsum("bij,bmj->bmi", k, pc)
    return uv[..., :2] / uv[..., 2:], pc[..., 2]


@pytest.fixture(scope="module")
def figure() -> tuple[Splats, NormalizeTransform]:
    return normalize_to_unit_box(figure_splats(), "RDF")


def test_object_projects_inside_every_sampled_camera(figure) -> None:  # noqa: ANN001
    splats, transform = figure
    cfg = OrbitCameraConfig.for_transform(transform, width=64, height=48)
    cams = sample_orbit(cfg, torch.Generator().manual_seed(0), count=64)
    # Each mean pushed 3σ (its largest σ) along ±x, ±y, ±z: the visible extent of every splat.
    reach = 3.0 * splats.scales.max(axis=1, keepdims=True)
    pts = np.concatenate([splats.means + s * reach * e for e in np.eye(3) for s in (-1.0, 1.0)]).astype(np.float64)
    uv, z = _project(cams, pts)
    assert (z > 0).all()
    assert (uv[..., 0] > 0).all() and (uv[..., 0] < 64).all()
    assert (uv[..., 1] > 0).all() and (uv[..., 1] < 48).all()
    # ... and it is not a speck: it spans a good part of the smaller image side.
    span = (uv[..., 1].max(1) - uv[..., 1].min(1)).max()
    assert span > 0.4 * 48


def test_sample_orbit_is_reproducible_and_in_range(figure) -> None:  # noqa: ANN001
    _, transform = figure
    cfg = OrbitCameraConfig.for_transform(transform, elevation_range=(-10.0, 30.0))
    a = sample_orbit(cfg, torch.Generator().manual_seed(5))
    b = sample_orbit(cfg, torch.Generator().manual_seed(5))
    c = sample_orbit(cfg, torch.Generator().manual_seed(6))
    assert a.count == 1 and a.viewmats.shape == (1, 4, 4) and a.Ks.shape == (1, 3, 3)
    torch.testing.assert_close(a.viewmats, b.viewmats)
    assert not torch.allclose(a.viewmats, c.viewmats)
    many = sample_orbit(cfg, torch.Generator().manual_seed(1), count=200)
    up = np.asarray(transform.up)
    offsets = many.centres.double().numpy() - np.asarray(cfg.centre)
    elevation = np.degrees(np.arcsin(offsets @ up / np.linalg.norm(offsets, axis=1)))
    assert elevation.min() >= -10.0 - 1e-4 and elevation.max() <= 30.0 + 1e-4
    assert elevation.max() - elevation.min() > 30.0
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), cfg.camera_distance, rtol=1e-5)


def test_evaluation_orbit_has_evenly_spaced_azimuths() -> None:
    cfg = OrbitCameraConfig.for_frame("RDF", evaluation_elevation=15.0)
    cams = evaluation_orbit(cfg)
    assert cams.count == 8
    up, front, right = cfg.orbit_basis()
    pos = cams.centres.double().numpy()
    azimuth = np.degrees(np.arctan2(pos @ right, pos @ front))
    np.testing.assert_allclose(np.diff(np.unwrap(np.radians(azimuth))), math.radians(45.0), atol=1e-5)
    assert abs(azimuth[0]) < 1e-4
    elevation = np.degrees(np.arcsin(pos @ up / np.linalg.norm(pos, axis=1)))
    np.testing.assert_allclose(elevation, 15.0, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), cfg.camera_distance, rtol=1e-5)


@pytest.mark.parametrize("frame", ["RDF", "RUB", "RFU", "LUF"])
def test_up_axis_appears_up_in_every_view(frame: str) -> None:
    cfg = OrbitCameraConfig.for_frame(frame, width=32, height=32)
    up, _front = frame_up_and_front(frame)
    cams = sample_orbit(cfg, torch.Generator().manual_seed(2), count=16)
    uv, _ = _project(cams, np.array([[0.0, 0.0, 0.0], list(0.3 * np.asarray(up))]))
    centre, top = uv[:, 0], uv[:, 1]
    assert (top[:, 1] < centre[:, 1] - 1.0).all(), "the up direction must point up the image (v decreasing)"
    np.testing.assert_allclose(top[:, 0], centre[:, 0], atol=1e-4)  # the orbit axis stays vertical
    # The camera's down axis (row 1 of R) has a negative component along up.
    down = cams.viewmats[:, 1, :3].double().numpy()
    assert (down @ np.asarray(up) < 0).all()


def test_rdf_front_view_is_the_asset_frame() -> None:
    """For an RDF asset the azimuth-0, elevation-0 camera's axes are the asset's own axes."""
    cfg = OrbitCameraConfig.for_frame("RDF")
    cams = orbit_cameras(cfg, torch.tensor([0.0]), torch.tensor([0.0]), dtype=torch.float64)
    torch.testing.assert_close(cams.viewmats[0, :3, :3], torch.eye(3, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(cams.centres[0], torch.tensor([0.0, 0.0, -cfg.camera_distance], dtype=torch.float64))


def test_frame_up_and_front() -> None:
    assert frame_up_and_front("RDF") == ((0.0, -1.0, 0.0), (0.0, 0.0, -1.0))
    assert frame_up_and_front("RUB") == ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    assert frame_up_and_front("RFU") == ((0.0, 0.0, 1.0), (0.0, -1.0, 0.0))


@st.composite
def _splats(draw: st.DrawFn) -> Splats:
    n = draw(st.integers(1, 12))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-50, 50, size=3)
    spread = 10.0 ** rng.uniform(-2, 2, size=3)
    q = rng.normal(size=(n, 4))
    return Splats(
        means=centre + rng.normal(size=(n, 3)) * spread,
        quats=q / np.linalg.norm(q, axis=1, keepdims=True),
        scales=10.0 ** rng.uniform(-3, 0, size=(n, 3)),
        opacities=rng.uniform(0, 1, size=n),
        sh=rng.normal(size=(n, 4, 3)),
    )


@settings(max_examples=25, deadline=None)
@given(_splats(), st.sampled_from(["RDF", "RUB", "RFU"]))
def test_normalize_round_trip(splats: Splats, frame: str) -> None:
    unit, tf = normalize_to_unit_box(splats, frame)
    if splats.count > 1 and np.ptp(splats.means, axis=0).max() > 0:
        np.testing.assert_allclose(np.ptp(unit.means.astype(np.float64), axis=0).max(), 1.0, rtol=1e-5)
    assert np.abs(unit.means).max() <= 0.5 + 1e-5
    np.testing.assert_array_equal(unit.quats, splats.quats)
    np.testing.assert_array_equal(unit.sh, splats.sh)
    back = tf.inverse(unit)
    tol = 1e-5 * max(1.0, float(np.abs(splats.means).max()))
    np.testing.assert_allclose(back.means, splats.means, atol=tol, rtol=1e-5)
    np.testing.assert_allclose(back.scales, splats.scales, rtol=1e-5)
    assert tf.up == frame_up_and_front(frame)[0]
    assert NormalizeTransform.from_json(tf.to_json()) == tf
    # Offsets (numpy and torch) and baked motion go back too.
    rng = np.random.default_rng(0)
    offsets = rng.normal(size=(2, splats.count, 3)).astype(np.float32)
    motion = BakedMotion(times=[0.0, 0.5], offsets=offsets, scales=np.stack([splats.scales] * 2))
    round_trip = tf.inverse_motion(tf.apply_motion(motion))
    np.testing.assert_allclose(round_trip.offsets, offsets, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(round_trip.scales, motion.scales, rtol=1e-5)
    t = torch.tensor(offsets, dtype=torch.float64)
    np.testing.assert_allclose(tf.inverse_offsets(tf.apply_offsets(t)).numpy(), offsets, rtol=1e-6, atol=1e-6)
    m = torch.tensor(splats.means, dtype=torch.float64)
    np.testing.assert_allclose(tf.inverse_means(tf.apply_means(m)).numpy(), splats.means, atol=tol, rtol=1e-6)


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"elevation_range": (-10.0, 90.0)}, r"elevation 90.0: must be strictly inside \(-90, 90\)"),
        ({"elevation_range": (30.0, -10.0)}, "low must not exceed high"),
        ({"fov_degrees": 0.0}, r"fov_degrees: value 0.0: must be in \(0, 180\)"),
        ({"fill": 1.5}, r"fill: value 1.5: must be in \(0, 1\)"),
        ({"up": (0.0, 0.0, 0.0)}, "up: value .*: must be a finite non-zero 3-vector"),
        ({"up": (0.0, 0.0, 1.0), "front": (0.0, 0.0, 2.0)}, "must not be parallel to up"),
        ({"distance": 0.1}, "distance: value 0.1: must exceed object_radius"),
        ({"width": 0}, "width: value 0: must be a positive integer"),
    ],
)
def test_bad_orbit_configs(changes: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        OrbitCameraConfig(**changes)


def test_normalize_rejects_empty_and_non_finite() -> None:
    with pytest.raises(ValueError, match="has no splats"):
        normalize_to_unit_box(Splats.empty(0))
    bad = Splats.empty(3)
    means = bad.means.copy()
    means[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"splats.means\[1\]: value \[0.0, 0.0, nan\]: not finite"):
        normalize_to_unit_box(bad.replace(means=means))
