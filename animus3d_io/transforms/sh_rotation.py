"""Exact rotation (and reflection) of real spherical-harmonic coefficients, degrees 0..3.

The basis is the one 3DGS evaluates (INRIA order, Condon–Shortley phase): within band ``l`` the
``2l+1`` coefficients are ordered ``m = -l..l`` and multiply the polynomials in
:func:`sh_basis`. A view-dependent colour is ``f(d) = Σ_k c_k Y_k(d)`` for a unit viewing
direction ``d`` (from the camera to the splat).

When the scene is mapped by an orthogonal matrix ``M`` (``p' = M p``) the colour seen along
``M d`` afterwards must equal the colour seen along ``d`` before: ``f'(M d) = f(d)``, i.e.
``f'(d) = f(Mᵀ d)``. Each band is an invariant subspace of O(3), so ``f'`` has coefficients
``c'_l = D_l(M) c_l`` with a ``(2l+1)×(2l+1)`` matrix per band (the real Wigner D-matrix in this
basis).

How ``D_l`` is computed (exactly, not by fitting an approximation): for a proper rotation ``R``,
``Y_l(Rᵀ d)`` is again a harmonic polynomial of degree ``l``, hence an exact linear combination
of the ``Y_l`` themselves. Evaluating both sides at a fixed set of well-spread directions gives a
consistent, overdetermined linear system ``A D_l = B`` with ``A = Y_l(dirs)`` and
``B = Y_l(Rᵀ dirs)``; its least-squares solution is the exact matrix up to float64 rounding
(the system has zero residual, and ``A`` is well conditioned, so the error is ~1e-15). For a
reflection ``M`` (det −1) we write ``M = −R`` with ``R = −M`` a proper rotation and use the parity
of the bands, ``Y_l(−d) = (−1)^l Y_l(d)``: ``D_l(M) = (−1)^l D_l(R)``.
"""

from __future__ import annotations

import numpy as np

from .signed import SignedPermutation, signed_permutation

SH_C1 = 0.4886025119029199
SH_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
SH_C3 = (
    -0.5900435899266435,
    2.890611442640554,
    -0.4570457994644658,
    0.3731763325901154,
    -0.4570457994644658,
    1.445305721320277,
    -0.5900435899266435,
)
_SH_C0 = 0.28209479177387814
ORTHOGONAL_TOLERANCE = 1e-6
"""A matrix counts as orthogonal when ``max |MᵀM − I| ≤ ORTHOGONAL_TOLERANCE``."""


def sh_basis(dirs: np.ndarray, degree: int = 3) -> np.ndarray:
    """The 3DGS real SH basis evaluated at directions.

    Args:
        dirs: ``[M, 3]`` unit directions (x, y, z).
        degree: highest band, 0..3.

    Returns:
        ``[M, (degree+1)²]`` float64 basis values, in the INRIA coefficient order, so that the
        colour along ``dirs[i]`` is ``0.5 + basis[i] @ coefficients``.
    """
    if degree not in (0, 1, 2, 3):
        raise ValueError(f"SH degree {degree!r}: must be 0, 1, 2 or 3")
    d = np.asarray(dirs, dtype=np.float64)
    x, y, z = d[:, 0], d[:, 1], d[:, 2]
    cols = [np.full_like(x, _SH_C0)]
    if degree >= 1:
        cols += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        cols += [
            SH_C2[0] * x * y,
            SH_C2[1] * y * z,
            SH_C2[2] * (2 * zz - xx - yy),
            SH_C2[3] * x * z,
            SH_C2[4] * (xx - yy),
        ]
    if degree >= 3:
        cols += [
            SH_C3[0] * y * (3 * xx - yy),
            SH_C3[1] * x * y * z,
            SH_C3[2] * y * (4 * zz - xx - yy),
            SH_C3[3] * z * (2 * zz - 3 * xx - 3 * yy),
            SH_C3[4] * x * (4 * zz - xx - yy),
            SH_C3[5] * z * (xx - yy),
            SH_C3[6] * x * (xx - 3 * yy),
        ]
    return np.stack(cols, axis=-1)


def _sample_directions() -> np.ndarray:
    """``[64, 3]`` fixed, well-spread unit directions (a Fibonacci sphere)."""
    n = 64
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


_DIRS = _sample_directions()


def check_orthogonal(matrix: np.ndarray, what: str = "matrix") -> np.ndarray:
    """Return ``matrix`` as float64 ``[3, 3]`` or raise ValueError if it is not orthogonal."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)):
        raise ValueError(f"{what}: expected a finite [3, 3] matrix, got shape {m.shape}")
    err = float(np.max(np.abs(m.T @ m - np.eye(3))))
    if err > ORTHOGONAL_TOLERANCE:
        raise ValueError(
            f"{what}: not orthogonal (max |MᵀM − I| = {err:.3g} > {ORTHOGONAL_TOLERANCE}); "
            "SH coefficients can only be rotated or mirrored, not sheared or scaled"
        )
    return m


def sh_rotation_blocks(matrix: np.ndarray, degree: int = 3) -> list[np.ndarray]:
    """The per-band matrices ``D_l`` for an orthogonal ``matrix`` (rotation or reflection).

    Args:
        matrix: ``[3, 3]`` orthogonal matrix M (det +1 or −1) mapping old to new coordinates.
        degree: highest band, 0..3.

    Returns:
        ``degree + 1`` float64 arrays, ``D_l`` of shape ``[2l+1, 2l+1]``, such that new band-``l``
        coefficients are ``D_l @ old``.
    """
    m = check_orthogonal(matrix)
    proper = m if np.linalg.det(m) > 0 else -m
    parity_flip = proper is not m
    a = sh_basis(_DIRS, degree)
    b = sh_basis(_DIRS @ proper, degree)  # rows are Y(Rᵀ d_i): (Rᵀ d)ᵀ = dᵀ R
    blocks = [np.ones((1, 1))]
    for lvl in range(1, degree + 1):
        sl = slice(lvl * lvl, (lvl + 1) * (lvl + 1))
        # Y(d)ᵀ D c = Y(Rᵀ d)ᵀ c for every c and sample direction d, i.e. A[:, sl] @ D = B[:, sl]
        d, *_ = np.linalg.lstsq(a[:, sl], b[:, sl], rcond=None)
        if parity_flip and lvl % 2 == 1:
            d = -d
        blocks.append(d)
    return blocks


def sh_rotation_matrix(matrix: np.ndarray, degree: int = 3) -> np.ndarray:
    """The block-diagonal ``[K, K]`` float64 matrix (K = (degree+1)²) of :func:`sh_rotation_blocks`."""
    blocks = sh_rotation_blocks(matrix, degree)
    k = (degree + 1) ** 2
    out = np.zeros((k, k))
    for lvl, d in enumerate(blocks):
        sl = slice(lvl * lvl, (lvl + 1) * (lvl + 1))
        out[sl, sl] = d
    return out


_CHUNK = 1 << 16


def rotate_sh(sh: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Rotate (or mirror) SH coefficients so that the colours follow the scene.

    Args:
        sh: ``[N, K, 3]`` coefficients, K = (d+1)² with d in 0..3, INRIA order.
        matrix: ``[3, 3]`` orthogonal M with ``p_new = M p_old``; det −1 (a mirror) is allowed.

    Returns:
        ``[N, K, 3]`` float32 coefficients with ``f_new(M d) = f_old(d)`` for every direction d.
        The DC term is unchanged. Axis-aligned changes (every frame conversion) only permute and
        negate coefficients, which is done exactly in float32; other rotations are applied in
        float64, in chunks of 65536 splats.

    Raises:
        ValueError: ``sh`` has the wrong shape or ``matrix`` is not orthogonal.
    """
    sh = np.asarray(sh)
    if sh.ndim != 3 or sh.shape[2] != 3:
        raise ValueError(f"sh: shape {sh.shape}: expected [N, K, 3]")
    return sh_rotator(matrix, sh.shape[1])(sh)


class ShRotator:
    """:func:`rotate_sh` for a fixed matrix and K, callable as ``f(sh [N, K, 3], out=None)``.

    The band matrices are computed once; ``out`` (C-contiguous float32, same shape) is filled and
    returned when given, so a writer can rotate chunk by chunk into one reused buffer. Every
    chunking gives the same bits as one call on the whole array, provided the chunks of the dense
    (non axis-aligned) path start at multiples of :attr:`chunk_rows`.

    Attributes:
        signed: the :class:`~animus3d_io.transforms.signed.SignedPermutation` of the coefficients
            when the change only permutes and negates them (e.g. every 180° turn and axis mirror),
            else None (a dense per-band matrix, applied in float64).
        chunk_rows: splats per chunk that keep a chunk cache-resident (signed) or that
            :func:`apply_linear` itself uses (dense).
    """

    def __init__(self, matrix: np.ndarray, k: int) -> None:
        degree = {1: 0, 4: 1, 9: 2, 16: 3}.get(k)
        if degree is None:
            raise ValueError(f"sh: K = {k}: K must be 1, 4, 9 or 16")
        check_orthogonal(matrix)
        self.k = k
        self._dense: np.ndarray | None = None
        self.signed: SignedPermutation | None
        if degree == 0:
            self.signed = None
        else:
            d = sh_rotation_matrix(matrix, degree)
            parts = signed_permutation(d)
            self.signed = None if parts is None else SignedPermutation(*parts, group=3)
            if parts is None:
                self._dense = d
        self.chunk_rows = _CHUNK if self._dense is not None else SIGNED_CHUNK

    def __call__(self, sh: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The rotated ``[N, K, 3]`` float32 coefficients (into ``out`` when given)."""
        if self.signed is not None:
            return self.signed(sh, out=out)
        if self._dense is not None:
            return _into(apply_linear(sh, self._dense), out)
        return _into(np.asarray(sh, np.float32), out, copy=True)


SIGNED_CHUNK = 1 << 12
"""Splats per chunk for signed-permutation SH (4096 · 16 · 12 B = 768 KiB: stays in L2)."""


def sh_rotator(matrix: np.ndarray, k: int) -> ShRotator:
    """A :class:`ShRotator` applying :func:`rotate_sh` for a fixed ``matrix`` and ``K``."""
    return ShRotator(matrix, k)


def _into(values: np.ndarray, out: np.ndarray | None, copy: bool = False) -> np.ndarray:
    if out is None:
        return values.copy() if copy else values
    out[...] = values
    return out


def apply_linear(values: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``out[n, i, c] = Σ_j matrix[i, j] · values[n, j, c]`` in float64 (BLAS, chunked), as float32."""
    n, k, c = values.shape
    out = np.empty(values.shape, dtype=np.float32)
    mt = np.ascontiguousarray(matrix.T)
    for start in range(0, n, _CHUNK):
        block = values[start : start + _CHUNK].astype(np.float64)
        m = block.shape[0]
        flat = block.transpose(0, 2, 1).reshape(m * c, k) @ mt  # [m*c, K]
        out[start : start + m] = flat.reshape(m, c, k).transpose(0, 2, 1)
    return out
