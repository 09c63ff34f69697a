"""Quaternion helpers (w, x, y, z order), float64 inside."""

from __future__ import annotations

import numpy as np


def slerp(q0: np.ndarray, q1: np.ndarray, u: float | np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of unit quaternions.

    Args:
        q0: ``[..., 4]`` start quaternions (w, x, y, z).
        q1: ``[..., 4]`` end quaternions, same shape.
        u: interpolation parameter in [0, 1], scalar or broadcastable to ``[...]``.

    Returns:
        ``[..., 4]`` float32 unit quaternions. When ``dot(q0, q1) < 0`` the end is negated first
        (q and −q are the same rotation), as USD's ``GfSlerp`` does.
    """
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)[..., None] if np.ndim(u) else float(u)
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    near = sin_t < 1e-6
    safe = np.where(near, 1.0, sin_t)
    w0 = np.where(near, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(near, u, np.sin(u * theta) / safe)
    out = w0 * a + w1 * b
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.astype(np.float32)


def quat_multiply(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Hamilton product ``q ⊗ r`` of ``[..., 4]`` (w, x, y, z) quaternions, float64."""
    q = np.asarray(q, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    w1, x1, y1, z1 = np.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(r, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """``[..., 4]`` unit quaternions (w, x, y, z) → ``[..., 3, 3]`` rotation matrices, float64."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """``[..., 3, 3]`` rotation matrices → ``[..., 4]`` unit quaternions (w, x, y, z), w ≥ 0."""
    m = np.asarray(m, dtype=np.float64)
    # Eigen-free, branch-stable: pick the largest of the four squared components.
    t = np.stack(
        [
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        axis=-1,
    )
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.maximum(np.take_along_axis(t, k[..., None], -1)[..., 0], 1e-300)) * 2
    m21_12 = m[..., 2, 1] - m[..., 1, 2]
    m02_20 = m[..., 0, 2] - m[..., 2, 0]
    m10_01 = m[..., 1, 0] - m[..., 0, 1]
    m01_10 = m[..., 0, 1] + m[..., 1, 0]
    m02p20 = m[..., 0, 2] + m[..., 2, 0]
    m12_21 = m[..., 1, 2] + m[..., 2, 1]
    cand = np.stack(
        [
            np.stack([s / 4, m21_12 / s, m02_20 / s, m10_01 / s], -1),
            np.stack([m21_12 / s, s / 4, m01_10 / s, m02p20 / s], -1),
            np.stack([m02_20 / s, m01_10 / s, s / 4, m12_21 / s], -1),
            np.stack([m10_01 / s, m02p20 / s, m12_21 / s, s / 4], -1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(cand, k[..., None, None], -2)[..., 0, :]
    q = np.where(q[..., :1] < 0, -q, q)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)
