"""The numba kernel of the PlayCanvas compressed PLY decoder (:mod:`animus3d_io.formats.ply_packed`).

One pass per splat, on every core, with the numpy decoder's arithmetic in the same order: positions and
log σ as ``lo·(1 − t) + hi·t`` in float64, σ its ``exp``, the DC from the colour bounds, the smallest-three
rotation, α and the SH bytes. Imported only through :func:`animus3d_io.accel.kernels`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

SQRT2 = math.sqrt(2.0)


@njit(cache=True, inline="always")
def _field(word, shift, bits):  # noqa: ANN001, ANN202 - a numba kernel
    top = (1 << bits) - 1
    return ((word >> shift) & top) / top


@njit(parallel=True, cache=True)
def decode(  # noqa: PLR0913 - the arrays of one file
    position: np.ndarray,
    rotation: np.ndarray,
    scale: np.ndarray,
    color: np.ndarray,
    bounds: np.ndarray,
    has_color: bool,
    rest: np.ndarray,
    sh_c0: float,
    norm_tolerance: float,
    means: np.ndarray,
    quats: np.ndarray,
    scales: np.ndarray,
    opacities: np.ndarray,
    sh: np.ndarray,
) -> tuple[int, int]:
    """Decode N splats into the output arrays (float32, preallocated).

    Args:
        position, rotation, scale, color: ``[N]`` uint32 packed words.
        bounds: ``[C, 12 or 18]`` float64 chunk bounds, in the order of ``POSITION_BOUNDS + SCALE_BOUNDS
            (+ COLOR_BOUNDS)``.
        has_color: the bounds hold the colour columns.
        rest: ``[N, 3(K − 1)]`` uint8 f_rest bytes, channel-major (``[N, 0]`` at degree 0).
        sh_c0: the degree-0 SH constant.
        norm_tolerance: how far from 1 a quaternion's norm may be to count as unit.
        means, scales: ``[N, 3]``; quats ``[N, 4]`` (w, x, y, z, not yet normalised); opacities ``[N]``;
            sh ``[N, K, 3]``.

    Returns:
        ``(overflowed, not_unit)``: how many positions or σ are not finite in float32, and how many
        quaternions (of overfull smallest three) are not unit length within ``norm_tolerance``.
    """
    n = position.shape[0]
    k1 = sh.shape[1] - 1
    overflowed = 0
    not_unit = 0
    for i in prange(n):
        b = bounds[i // 256]
        for axis in range(3):
            shift = 21 if axis == 0 else (11 if axis == 1 else 0)
            bits = 10 if axis == 1 else 11
            t = _field(position[i], shift, bits)
            means[i, axis] = b[axis] * (1.0 - t) + b[3 + axis] * t
            t = _field(scale[i], shift, bits)
            scales[i, axis] = math.exp(b[6 + axis] * (1.0 - t) + b[9 + axis] * t)
            if not (np.isfinite(means[i, axis]) and np.isfinite(scales[i, axis])):
                overflowed += 1
        word = color[i]
        for c in range(3):
            t = _field(word, 24 - 8 * c, 8)
            if has_color:
                t = b[12 + c] * (1.0 - t) + b[15 + c] * t
            sh[i, 0, c] = (t - 0.5) / sh_c0
        opacities[i] = np.float32(word & 0xFF) / np.float32(255.0)
        word = rotation[i]
        s0 = (_field(word, 20, 10) - 0.5) * SQRT2
        s1 = (_field(word, 10, 10) - 0.5) * SQRT2
        s2 = (_field(word, 0, 10) - 0.5) * SQRT2
        derived = math.sqrt(max(0.0, 1.0 - (s0 * s0 + s1 * s1 + s2 * s2)))
        largest = word >> 30
        at = 0
        for c in range(4):
            if c == largest:
                quats[i, c] = derived
            else:
                quats[i, c] = s0 if at == 0 else (s1 if at == 1 else s2)
                at += 1
        norm = 0.0
        for c in range(4):
            norm += np.float64(quats[i, c]) * np.float64(quats[i, c])
        if abs(math.sqrt(norm) - 1.0) > norm_tolerance:
            not_unit += 1
        for j in range(k1):
            for c in range(3):
                code = rest[i, c * k1 + j]
                if code == 0:
                    sh[i, 1 + j, c] = -4.0
                elif code == 255:
                    sh[i, 1 + j, c] = 4.0
                else:
                    sh[i, 1 + j, c] = np.float32(code) * np.float32(1.0 / 32.0) + np.float32(1.0 / 64.0 - 4.0)
    return overflowed, not_unit
