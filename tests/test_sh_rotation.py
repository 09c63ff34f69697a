"""Exact SH rotation: colours follow the scene for rotations and mirrors, degrees 0..3."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from animus3d_io.transforms import rotate_sh, sh_basis, sh_rotation_blocks, sh_rotation_matrix


def reference_eval(sh: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """Colour-minus-0.5 of ``sh [N,K,3]`` along ``dirs [M,3]``, written out as 3DGS's renderer does."""
    x, y, z = (dirs[:, i][None, :, None] for i in range(3))
    c = lambda k: sh[:, None, k, :].astype(np.float64)  # noqa: E731
    k = sh.shape[1]
    out = 0.28209479177387814 * c(0) + 0 * x
    if k > 1:
        out = out - 0.4886025119029199 * y * c(1) + 0.4886025119029199 * z * c(2) - 0.4886025119029199 * x * c(3)
    if k > 4:
        xx, yy, zz, xy, yz, xz = x * x, y * y, z * z, x * y, y * z, x * z
        out = (
            out
            + 1.0925484305920792 * xy * c(4)
            - 1.0925484305920792 * yz * c(5)
            + 0.31539156525252005 * (2 * zz - xx - yy) * c(6)
            - 1.0925484305920792 * xz * c(7)
            + 0.5462742152960396 * (xx - yy) * c(8)
        )
    if k > 9:
        out = (
            out
            - 0.5900435899266435 * y * (3 * xx - yy) * c(9)
            + 2.890611442640554 * xy * z * c(10)
            - 0.4570457994644658 * y * (4 * zz - xx - yy) * c(11)
            + 0.3731763325901154 * z * (2 * zz - 3 * xx - 3 * yy) * c(12)
            - 0.4570457994644658 * x * (4 * zz - xx - yy) * c(13)
            + 1.445305721320277 * z * (xx - yy) * c(14)
            - 0.5900435899266435 * x * (xx - 3 * yy) * c(15)
        )
    return out  # [N, M, 3]


def random_orthogonal(rng: np.random.Generator, mirror: bool) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return -q if mirror else q


def unit_dirs(rng: np.random.Generator, m: int) -> np.ndarray:
    d = rng.normal(size=(m, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), degree=st.integers(0, 3), mirror=st.booleans())
def test_colour_along_rotated_direction_is_unchanged(seed: int, degree: int, mirror: bool) -> None:
    rng = np.random.default_rng(seed)
    sh = rng.normal(size=(6, (degree + 1) ** 2, 3)).astype(np.float32)
    m = random_orthogonal(rng, mirror)
    dirs = unit_dirs(rng, 20)
    after = rotate_sh(sh, m)
    assert after.dtype == np.float32 and after.shape == sh.shape
    before_colour = reference_eval(sh, dirs)
    after_colour = reference_eval(after, dirs @ m.T)  # direction d becomes M d
    np.testing.assert_allclose(after_colour, before_colour, rtol=0, atol=2e-6 * max(1.0, np.abs(sh).max()))


@pytest.mark.parametrize(
    "m",
    [
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
        np.diag([1.0, -1.0, 1.0]),
        -np.eye(3),
        np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, 1]]),
    ],
    ids=["RDF->RUB", "rot180z", "mirror-y", "point-reflection", "swap-xy"],
)
def test_axis_changes(m: np.ndarray) -> None:
    rng = np.random.default_rng(1)
    sh = rng.normal(size=(4, 16, 3))
    dirs = unit_dirs(rng, 30)
    np.testing.assert_allclose(reference_eval(rotate_sh(sh, m), dirs @ m.T), reference_eval(sh, dirs), atol=3e-6)


def test_point_reflection_is_band_parity() -> None:
    """Y_l(−d) = (−1)^l Y_l(d): the point reflection flips exactly the odd bands."""
    d = sh_rotation_matrix(-np.eye(3), 3)
    parity = np.concatenate([np.full(2 * lvl + 1, (-1.0) ** lvl) for lvl in range(4)])
    np.testing.assert_allclose(d, np.diag(parity), atol=1e-12)


def test_rotation_about_z_matches_closed_form() -> None:
    """About z, band 1 in (−y, z, −x) order turns like (y, x) by the angle; z stays."""
    a = 0.7
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    d1 = sh_rotation_blocks(rz, 1)[1]
    # coefficient vector c multiplies (−C1 y, C1 z, −C1 x); f'(d) = f(Rᵀd)
    expected = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    np.testing.assert_allclose(d1, expected, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), mirror_a=st.booleans(), mirror_b=st.booleans())
def test_composition_and_inverse(seed: int, mirror_a: bool, mirror_b: bool) -> None:
    rng = np.random.default_rng(seed)
    a, b = random_orthogonal(rng, mirror_a), random_orthogonal(rng, mirror_b)
    da, db, dba = (sh_rotation_matrix(x) for x in (a, b, b @ a))
    np.testing.assert_allclose(db @ da, dba, atol=1e-12)
    np.testing.assert_allclose(sh_rotation_matrix(a.T) @ da, np.eye(16), atol=1e-12)
    np.testing.assert_allclose(da @ da.T, np.eye(16), atol=1e-12)
    sh = rng.normal(size=(3, 16, 3)).astype(np.float32)
    back = rotate_sh(rotate_sh(sh, a), a.T)
    np.testing.assert_allclose(back, sh, atol=2e-6)


def test_basis_is_orthonormal_on_the_sphere() -> None:
    """A Fibonacci-sphere quadrature of Y_i Y_j integrates to δ_ij (checks every constant)."""
    n = 20000
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = i * np.pi * (3 - np.sqrt(5))
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    y = sh_basis(dirs, 3)
    gram = 4 * np.pi * (y.T @ y) / n
    np.testing.assert_allclose(gram, np.eye(16), atol=1e-4)
    sh = np.random.default_rng(2).normal(size=(2, 16, 3))
    np.testing.assert_allclose(np.einsum("mk,nkc->nmc", y[:50], sh), reference_eval(sh, dirs[:50]), atol=1e-12)


def test_dc_is_untouched_and_degree_zero_works() -> None:
    sh = np.arange(12, dtype=np.float32).reshape(4, 1, 3)
    out = rotate_sh(sh, np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(out, sh)
    out3 = rotate_sh(np.ones((2, 16, 3)), random_orthogonal(np.random.default_rng(3), True))
    np.testing.assert_array_equal(out3[:, 0], np.ones((2, 3)))


def test_large_input_is_processed_in_chunks() -> None:
    rng = np.random.default_rng(4)
    sh = rng.normal(size=(70000, 9, 3)).astype(np.float32)
    m = random_orthogonal(rng, False)
    out = rotate_sh(sh, m)
    np.testing.assert_allclose(out[-3:], rotate_sh(sh[-3:], m), atol=0)


@pytest.mark.parametrize(
    ("sh", "m", "match"),
    [
        (np.zeros((2, 5, 3)), np.eye(3), r"K must be 1, 4, 9 or 16"),
        (np.zeros((2, 4)), np.eye(3), r"expected \[N, K, 3\]"),
        (np.zeros((2, 4, 3)), 2 * np.eye(3), r"not orthogonal"),
        (np.zeros((2, 4, 3)), np.eye(4), r"expected a finite \[3, 3\] matrix"),
        (np.zeros((2, 4, 3)), np.full((3, 3), np.nan), r"expected a finite \[3, 3\] matrix"),
        (np.zeros((2, 1, 3)), np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]]), r"not orthogonal"),
    ],
)
def test_bad_input_is_refused(sh: np.ndarray, m: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        rotate_sh(sh, m)
