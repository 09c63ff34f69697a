"""convert_frame / transform_asset: positions, orientations (covariances), SH and baked frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from animus3d_io import BakedMotion, CoordinateFrame, SplatAsset, Splats
from animus3d_io.quaternions import quat_to_matrix
from animus3d_io.transforms import TransformedMotion, convert_frame, rotate_sh, sh_basis, transform_asset
from tests.strategies import all_frame_codes, random_asset

ALL_FRAMES = all_frame_codes()


TAGGED = {"n": 7, "sh_degree": 3, "extras": ("tag",), "scale_range": (0.01, 1.0), "sh_scale": 1.0, "offset_scale": 0.1}
"""The assets here: SH degree 3 (every band rotates), σ in [0.01, 1] and an integer ``tag`` extra
that a frame change must leave untouched."""


def covariances(quats: np.ndarray, scales: np.ndarray) -> np.ndarray:
    r = quat_to_matrix(quats)
    s2 = scales.astype(np.float64) ** 2
    return np.einsum("...ij,...j,...kj->...ik", r, s2, r)


def assert_same_asset(a: SplatAsset, b: SplatAsset, atol: float = 2e-6) -> None:
    """Equal geometry; quaternions compared as rotations (q ~ −q)."""
    for name in ("means", "scales", "opacities", "sh"):
        np.testing.assert_allclose(getattr(a.splats, name), getattr(b.splats, name), atol=atol, err_msg=name)
    dots = np.abs(np.sum(a.splats.quats.astype(np.float64) * b.splats.quats, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=atol)
    if a.motion is not None:
        np.testing.assert_allclose(a.motion.offsets, b.motion.offsets, atol=atol)
        dots = np.abs(np.sum(a.motion.quats.astype(np.float64) * b.motion.quats, axis=-1))
        np.testing.assert_allclose(dots, 1.0, atol=atol)
        np.testing.assert_allclose(a.motion.scales, b.motion.scales, atol=atol)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), src=st.sampled_from(ALL_FRAMES), dst=st.sampled_from(ALL_FRAMES))
def test_everything_follows_the_frame_change(seed: int, src: str, dst: str) -> None:
    asset = random_asset(seed, frames=3, frame=src, **TAGGED)
    out = convert_frame(asset, dst)
    m = CoordinateFrame(src).matrix_to(dst)
    assert out.metadata.frame.code == dst
    np.testing.assert_allclose(out.splats.means, asset.splats.means @ m.T, atol=1e-6)
    # Σ_after = M Σ_before Mᵀ exactly, also for mirrors (det M = −1)
    np.testing.assert_allclose(
        covariances(out.splats.quats, out.splats.scales),
        m @ covariances(asset.splats.quats, asset.splats.scales) @ m.T,
        atol=1e-6,
    )
    np.testing.assert_allclose(np.linalg.norm(out.splats.quats, axis=-1), 1.0, atol=1e-6)
    # colour along M d after = colour along d before
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(10, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    before = np.einsum("mk,nkc->nmc", sh_basis(d), asset.splats.sh.astype(np.float64))
    after = np.einsum("mk,nkc->nmc", sh_basis(d @ m.T), out.splats.sh.astype(np.float64))
    np.testing.assert_allclose(after, before, atol=2e-5)
    # every baked frame, seen as full splats, equals the converted frame of the original
    for k in range(asset.motion.num_frames):
        f_in, f_out = asset.motion.frame_splats(k, asset.splats), out.motion.frame_splats(k, out.splats)
        np.testing.assert_allclose(f_out.means, f_in.means @ m.T, atol=1e-5)
        np.testing.assert_allclose(
            covariances(f_out.quats, f_out.scales), m @ covariances(f_in.quats, f_in.scales) @ m.T, atol=1e-6
        )
    np.testing.assert_array_equal(out.motion.opacities, asset.motion.opacities)
    np.testing.assert_array_equal(out.splats.extras["tag"], asset.splats.extras["tag"])


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    a=st.sampled_from(ALL_FRAMES),
    b=st.sampled_from(ALL_FRAMES),
    c=st.sampled_from(ALL_FRAMES),
)
def test_composition_and_inverse_are_identity(seed: int, a: str, b: str, c: str) -> None:
    asset = random_asset(seed, frames=3, frame=a, **TAGGED)
    assert_same_asset(convert_frame(convert_frame(asset, b), a), asset)
    assert_same_asset(convert_frame(convert_frame(asset, b), c), convert_frame(asset, c))


def test_same_frame_is_a_copy_and_input_is_untouched() -> None:
    asset = random_asset(0, frames=3, **TAGGED)
    means = asset.splats.means.copy()
    same = convert_frame(asset, "RDF")
    assert same is not asset and same.splats is asset.splats
    out = convert_frame(asset, CoordinateFrame("RUB"))
    np.testing.assert_array_equal(asset.splats.means, means)
    assert asset.metadata.frame.code == "RDF" and out.metadata.frame.code == "RUB"
    # RDF -> RUB is a 180° turn about x: y and z flip sign
    np.testing.assert_array_equal(out.splats.means, means * [1, -1, -1])


def test_mirror_quaternion_is_minus_m_times_r() -> None:
    """Under a mirror M the stored rotation is (−M)·R: a proper rotation with the same covariance."""
    asset = random_asset(5, frame="RUB", **TAGGED)
    out = convert_frame(asset, "RUF")  # flip z: det −1
    m = np.diag([1.0, 1.0, -1.0])
    r_after = quat_to_matrix(out.splats.quats)
    np.testing.assert_allclose(r_after, (-m) @ quat_to_matrix(asset.splats.quats), atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(r_after), 1.0, atol=1e-6)
    np.testing.assert_array_equal(out.splats.scales, asset.splats.scales)


def test_transform_asset_similarity() -> None:
    asset = random_asset(2, frames=3, **TAGGED)
    rng = np.random.default_rng(2)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    mat = np.eye(4)
    mat[:3, :3] = 2.5 * q
    mat[:3, 3] = [1.0, -2.0, 3.0]
    out = transform_asset(asset, mat)
    np.testing.assert_allclose(out.splats.means, asset.splats.means @ (2.5 * q).T + [1, -2, 3], atol=1e-5)
    np.testing.assert_allclose(out.splats.scales, asset.splats.scales * 2.5, rtol=1e-6)
    np.testing.assert_allclose(out.motion.offsets, asset.motion.offsets @ (2.5 * q).T, atol=1e-6)
    np.testing.assert_allclose(out.splats.sh, rotate_sh(asset.splats.sh, q), atol=1e-6)
    np.testing.assert_allclose(
        covariances(out.splats.quats, out.splats.scales),
        6.25 * (q @ covariances(asset.splats.quats, asset.splats.scales) @ q.T),
        atol=1e-5,
    )
    assert out.metadata == asset.metadata
    back = transform_asset(out, np.linalg.inv(mat))
    assert_same_asset(back, asset, atol=1e-5)


@pytest.mark.parametrize(
    ("matrix", "match"),
    [
        (np.diag([1.0, 2.0, 1.0, 1.0]), "not a similarity"),
        (np.array([[1.0, 0.3, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]), "not a similarity"),
        (np.diag([0.0, 0.0, 0.0, 1.0]), "singular"),
        (np.array([[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]), "last row"),
        (np.eye(2), "expected a finite"),
    ],
)
def test_transform_asset_refuses_non_similarities(matrix: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        transform_asset(random_asset(0, **TAGGED), matrix)


class _FakeField:
    """A motion that is not baked: offset = t · (x, 0, 0) per splat (in its own frame)."""

    kind = "field"

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        times = np.array([0.0, 1.0]) if times is None else np.asarray(times)
        off = (
            times[:, None, None]
            * np.stack([canonical.means[:, 0], np.zeros(canonical.count), np.zeros(canonical.count)], -1)[None]
        )
        return BakedMotion(times=times, offsets=off)


def test_non_baked_motion_is_wrapped_not_baked() -> None:
    asset = random_asset(3, **TAGGED).replace(motion=_FakeField())
    out = convert_frame(asset, "RUB")
    assert isinstance(out.motion, TransformedMotion) and out.motion.kind == "field"
    baked_out = out.motion.to_baked(out.splats)
    baked_in = asset.motion.to_baked(asset.splats)
    m = CoordinateFrame("RDF").matrix_to("RUB")
    np.testing.assert_allclose(baked_out.offsets, baked_in.offsets @ m.T, atol=1e-6)
    back = convert_frame(out, "RDF")
    assert back.motion is asset.motion  # composing with the inverse unwraps the field
