"""Conversions between stored (raw) and activated splat values, done in float64.

3DGS PLY files store ``log σ``, ``logit α`` and unnormalised quaternions; the asset holds linear
σ, linear α and unit quaternions. The endpoints α=0, α=1 and σ=0 have no finite raw value, so they
are written as the raw value of the nearest float32 inside the open interval (documented in
``docs/formats.md``): the activation read back differs by at most one float32 ulp.
"""

from __future__ import annotations

import numpy as np

_F32_TINY = float(np.finfo(np.float32).tiny)  # smallest normal float32
_F32_BELOW_ONE = float(np.nextafter(np.float32(1.0), np.float32(0.0)))


def sigmoid(raw: np.ndarray) -> np.ndarray:
    """Logistic function in float64, returned as float32 (numerically stable for large |x|)."""
    x = np.asarray(raw, dtype=np.float64)
    e = np.exp(-np.abs(x))  # exp(-x) for x >= 0 and exp(x) for x < 0: never overflows
    return (np.where(x >= 0, 1.0, e) / (1.0 + e)).astype(np.float32)


def logit(alpha: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sigmoid`, float64 in, float32 out; α=0 and α=1 map to finite values."""
    a = np.asarray(alpha, dtype=np.float64)
    a = np.where(a <= 0.0, _F32_TINY, np.where(a >= 1.0, _F32_BELOW_ONE, a))
    return (np.log(a) - np.log1p(-a)).astype(np.float32)


def exp_scale(raw: np.ndarray) -> np.ndarray:
    """``σ = exp(log σ)`` in float64, returned as float32."""
    return np.exp(np.asarray(raw, dtype=np.float64)).astype(np.float32)


def log_scale(sigma: np.ndarray) -> np.ndarray:
    """``log σ`` in float64, returned as float32; σ=0 maps to log of the smallest normal float32."""
    s = np.asarray(sigma, dtype=np.float64)
    return np.log(np.where(s <= 0.0, _F32_TINY, s)).astype(np.float32)


def normalize_quats(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normalise ``[..., 4]`` quaternions in float64.

    Returns:
        ``(unit [..., 4] float32, zero_mask [...] bool)``: rows whose norm is zero (or not finite)
        are left as they are and flagged in the mask, so the caller can report them.
    """
    q = np.asarray(raw, dtype=np.float64)
    sq = q * q
    norm = np.sqrt(((sq[..., 0] + sq[..., 1]) + sq[..., 2]) + sq[..., 3])  # linalg.norm's order
    bad = ~(np.isfinite(norm) & (norm > 0))
    safe = np.where(bad, 1.0, norm)[..., None]
    return (q / safe).astype(np.float32), bad


SH_C0 = 0.28209479177387814
"""Degree-0 real SH constant: colour = 0.5 + SH_C0 · DC."""


def sh_degree_from_count(k: int) -> int | None:
    """The degree d with ``(d+1)² == k`` for d in 0..3, else None."""
    for d in range(4):
        if (d + 1) ** 2 == k:
            return d
    return None
