"""Numeric helpers shared by the USD writer, reader and validator (numpy only, no pxr).

- :func:`splat_bounds`: the tight axis-aligned box of every splat's kσ ellipsoid, which is
  what we author as ``extent`` and what the validator checks an extent against.
- fallback encodings: ``widths`` from σ and ``displayColor`` from the DC coefficient.
"""

from __future__ import annotations

import numpy as np

from ...activations import SH_C0
from ...quaternions import quat_to_matrix
from .layout import EXTENT_SIGMAS


def ellipsoid_half_extents(quats: np.ndarray, scales: np.ndarray, sigmas: float = EXTENT_SIGMAS) -> np.ndarray:
    """Half sizes of the axis-aligned boxes around each splat's ``sigmas``·σ ellipsoid.

    For an ellipsoid ``R diag(s) u`` with ‖u‖ ≤ 1 the half extent along world axis i is
    ``‖(R diag(s))[i, :]‖``, which is tight.

    Args:
        quats: ``[N, 4]`` unit quaternions (w, x, y, z).
        scales: ``[N, 3]`` linear σ.
        sigmas: how many σ the box covers.

    Returns:
        ``[N, 3]`` float64 half extents.
    """
    rot = quat_to_matrix(np.asarray(quats, np.float64))  # [N, 3, 3]
    rs = rot * (np.abs(np.asarray(scales, np.float64)) * sigmas)[:, None, :]
    return np.sqrt(np.einsum("nij,nij->ni", rs, rs))


def splat_bounds(positions: np.ndarray, quats: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """``[2, 3]`` float64 ``(min, max)`` covering every splat's 3σ ellipsoid; zeros when N = 0."""
    if positions.shape[0] == 0:
        return np.zeros((2, 3), np.float64)
    half = ellipsoid_half_extents(quats, scales)
    p = np.asarray(positions, np.float64)
    return np.stack([(p - half).min(axis=0), (p + half).max(axis=0)])


def extent_f32(bounds: np.ndarray) -> np.ndarray:
    """``[2, 3]`` float32 extent that still contains ``bounds`` after rounding (rounded outward)."""
    lo = bounds[0].astype(np.float32)
    hi = bounds[1].astype(np.float32)
    lo = np.where(lo.astype(np.float64) > bounds[0], np.nextafter(lo, np.float32(-np.inf)), lo)
    hi = np.where(hi.astype(np.float64) < bounds[1], np.nextafter(hi, np.float32(np.inf)), hi)
    return np.stack([lo, hi]).astype(np.float32)


def widths_from_scales(scales: np.ndarray) -> np.ndarray:
    """``[N]`` float32 point widths: the diameter 2·σ̄ of the sphere with the same volume at 1σ.

    σ̄ is the geometric mean of the three σ; the fallback reader inverts this as σ = width / 2.
    """
    s = np.abs(np.asarray(scales, np.float64))
    return (2.0 * np.cbrt(s[:, 0] * s[:, 1] * s[:, 2])).astype(np.float32)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1), float64."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * np.power(np.maximum(c, 0.0), 1 / 2.4) - 0.055)


def display_colors(dc: np.ndarray, color_space: str) -> np.ndarray:
    """``[N, 3]`` float32 linear ``displayColor`` = clamp(0.5 + SH_C0·DC), decoded from sRGB if needed."""
    c = np.clip(0.5 + SH_C0 * np.asarray(dc, np.float64), 0.0, 1.0)
    if color_space == "srgb_rec709_display":
        c = srgb_to_linear(c)
    return c.astype(np.float32)


def dc_from_display_colors(colors: np.ndarray, color_space: str) -> np.ndarray:
    """``[N, 3]`` float32 DC coefficients whose :func:`display_colors` are ``colors``."""
    c = np.asarray(colors, np.float64)
    if color_space == "srgb_rec709_display":
        c = linear_to_srgb(c)
    return ((c - 0.5) / SH_C0).astype(np.float32)
