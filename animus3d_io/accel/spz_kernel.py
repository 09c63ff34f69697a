"""The numba kernel of the SPZ decoder (:mod:`animus3d_io.formats.spz_codec`, versions 3 and 4).

One pass per splat, on every core, with the numpy decoder's arithmetic in the same order: the 24-bit
positions, the σ, α and colour tables, the smallest-three rotation normalised in float64, and the SH bytes
as ``b · 2⁻⁷ − 1`` in float32. Imported only through :func:`animus3d_io.accel.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

SQRT1_2 = math.sqrt(0.5)
ROTATION_MAG = 511


@njit(cache=True, inline="always")
def _component(word, shift):  # noqa: ANN001, ANN202 - a numba kernel
    field = (word >> shift) & 0x3FF
    value = (SQRT1_2 * (field & ROTATION_MAG)) / ROTATION_MAG
    return -value if field & 512 else value


@njit(parallel=True, cache=True)
def decode(  # noqa: PLR0913 - the blocks of one file
    positions: np.ndarray,
    fractional_bits: int,
    scales_block: np.ndarray,
    alphas_block: np.ndarray,
    colors_block: np.ndarray,
    rotations_block: np.ndarray,
    sh_block: np.ndarray,
    sh_dims: int,
    scale_lut: np.ndarray,
    alpha_lut: np.ndarray,
    color_lut: np.ndarray,
    means: np.ndarray,
    quats: np.ndarray,
    scales: np.ndarray,
    opacities: np.ndarray,
    sh: np.ndarray,
) -> int:
    """Decode N splats into the output arrays (float32, preallocated).

    Args:
        positions: ``[N·9]`` uint8 (three little-endian int24 per splat).
        fractional_bits: the header's fixed-point bits.
        scales_block, colors_block: ``[N·3]`` uint8; alphas_block ``[N]``; rotations_block ``[N·4]``
            (little-endian smallest-three words).
        sh_block: ``[N·3·D]`` uint8, coefficient-major, channel-inner; D = ``sh_dims`` (the file's).
        scale_lut, alpha_lut, color_lut: ``[256]`` float32 tables of :mod:`~animus3d_io.formats.spz_codec`.
        means, scales: ``[N, 3]``; quats ``[N, 4]`` (w, x, y, z); opacities ``[N]``; sh ``[N, K, 3]``
            (coefficients beyond K − 1 are dropped: degree 4 read as 3).

    Returns:
        How many rotations are overfull (their three stored components' squares sum above 1).
    """
    n = means.shape[0]
    kept = sh.shape[1] - 1
    denominator = np.float64(1 << fractional_bits)
    overfull = 0
    for i in prange(n):
        for axis in range(3):
            at = 9 * i + 3 * axis
            raw = np.int32(positions[at]) | (np.int32(positions[at + 1]) << 8) | (np.int32(positions[at + 2]) << 16)
            signed = (raw ^ 0x800000) - 0x800000
            means[i, axis] = np.float64(signed) / denominator
            scales[i, axis] = scale_lut[scales_block[3 * i + axis]]
            sh[i, 0, axis] = color_lut[colors_block[3 * i + axis]]
        opacities[i] = alpha_lut[alphas_block[i]]
        at = 4 * i
        word = (
            np.uint32(rotations_block[at])
            | (np.uint32(rotations_block[at + 1]) << 8)
            | (np.uint32(rotations_block[at + 2]) << 16)
            | (np.uint32(rotations_block[at + 3]) << 24)
        )
        largest = word >> 30
        s0 = _component(word, 20)
        s1 = _component(word, 10)
        s2 = _component(word, 0)
        sum_sq = (s2 * s2 + s1 * s1) + s0 * s0
        if sum_sq > 1.0 + 1e-9:
            overfull += 1
        derived = math.sqrt(max(0.0, 1.0 - sum_sq))
        if largest == 0:  # the derived component goes where the largest was; the stored three keep their order
            x, y, z, w = derived, s0, s1, s2
        elif largest == 1:
            x, y, z, w = s0, derived, s1, s2
        elif largest == 2:
            x, y, z, w = s0, s1, derived, s2
        else:
            x, y, z, w = s0, s1, s2, derived
        norm = math.sqrt(((x * x + y * y) + z * z) + w * w)
        quats[i, 0] = w / norm
        quats[i, 1] = x / norm
        quats[i, 2] = y / norm
        quats[i, 3] = z / norm
        base = 3 * sh_dims * i
        for j in range(kept):
            for c in range(3):
                sh[i, 1 + j, c] = np.float32(sh_block[base + 3 * j + c]) * np.float32(1.0 / 128.0) - np.float32(1.0)
    return overfull
