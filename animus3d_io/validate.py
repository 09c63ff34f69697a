"""Semantic validation of an asset: shapes, finite values, unit quaternions, ranges, times."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .activations import sh_degree_from_count
from .errors import Problem, ValidationError
from .metadata import COLOR_SPACES
from .splats import Splats

if TYPE_CHECKING:
    from .asset import SplatAsset
    from .motion import BakedMotion

QUAT_NORM_TOLERANCE = 1e-3
"""A quaternion counts as unit when ``| ‖q‖ − 1 | ≤ QUAT_NORM_TOLERANCE`` (covers half floats)."""


def _first(mask: np.ndarray, values: np.ndarray, attribute: str, message: str) -> list[Problem]:
    """One Problem for the first row (first axis) where ``mask`` holds, with the count of such rows."""
    if mask.size == 0:
        return []
    if mask.ndim > 1:
        mask = np.asarray(mask.reshape(mask.shape[0], -1).any(axis=1))
    if not mask.any():
        return []
    index = int(np.argmax(mask))
    row = values[index]
    value = row.tolist() if isinstance(row, np.ndarray) else float(row)
    return [Problem(attribute, index, value, message, count=int(mask.sum()))]


def _shape(attribute: str, array: np.ndarray | None, expected: tuple) -> list[Problem]:
    if array is None:
        return []
    ok = array.ndim == len(expected) and all(e is None or s == e for s, e in zip(array.shape, expected))
    if ok:
        return []
    want = "[" + ", ".join("*" if e is None else str(e) for e in expected) + "]"
    return [Problem(attribute, None, list(array.shape), f"shape must be {want}")]


def _within(array: np.ndarray, low: float, high: float) -> bool:
    """Whether every value lies in ``[low, high]`` (NaN does not), by two reductions and no temporary array.

    ``min`` and ``max`` propagate NaN, so a NaN anywhere fails the test; the located checks run only then.
    """
    return array.size == 0 or bool(low <= array.min() and array.max() <= high)


def _finite(attribute: str, array: np.ndarray) -> list[Problem]:
    if not np.issubdtype(array.dtype, np.floating):
        return []
    if array.size == 0 or (np.isfinite(array.min()) and np.isfinite(array.max())):
        return []  # the fast path (min and max propagate NaN): no NaN, no ±Inf; the mask below costs 5× as much
    bad = ~np.isfinite(array)
    return _first(bad, array, attribute, "not finite (NaN or Inf)")


def _splat_checks(prefix: str, s: Splats, n: int) -> list[Problem]:
    out: list[Problem] = []
    out += _shape(f"{prefix}.means", s.means, (n, 3))
    out += _shape(f"{prefix}.quats", s.quats, (n, 4))
    out += _shape(f"{prefix}.scales", s.scales, (n, 3))
    out += _shape(f"{prefix}.opacities", s.opacities, (n,))
    out += _shape(f"{prefix}.sh", s.sh, (n, None, 3))
    if s.sh.ndim == 3 and sh_degree_from_count(s.sh.shape[1]) is None:
        out.append(Problem(f"{prefix}.sh", None, s.sh.shape[1], "K must be (d+1)² for d in 0..3"))
    if out:
        return out
    for name in ("means", "quats", "scales", "opacities", "sh"):
        out += _finite(f"{prefix}.{name}", getattr(s, name))
    out += _quat_checks(f"{prefix}.quats", s.quats)
    if not _within(s.scales, 0.0, np.inf):
        out += _first(s.scales < 0, s.scales, f"{prefix}.scales", "σ must be ≥ 0")
    out += _opacity_checks(f"{prefix}.opacities", s.opacities)
    for key, extra in s.extras.items():
        if extra.ndim == 0 or extra.shape[0] != n:
            out.append(Problem(f"{prefix}.extras[{key!r}]", None, list(extra.shape), f"first axis must be N={n}"))
    return out


def _quat_checks(attribute: str, quats: np.ndarray) -> list[Problem]:
    norm = np.linalg.norm(quats.astype(np.float64), axis=-1)
    bad = np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE
    bad &= np.isfinite(norm)
    return _first(bad, quats, attribute, f"not a unit quaternion (|‖q‖−1| > {QUAT_NORM_TOLERANCE})")


def _opacity_checks(attribute: str, opacities: np.ndarray) -> list[Problem]:
    if _within(opacities, 0.0, 1.0):
        return []
    return _first((opacities < 0) | (opacities > 1), opacities, attribute, "α must be in [0, 1]")


def _motion_checks(m: BakedMotion, n: int) -> list[Problem]:
    out: list[Problem] = []
    t = m.num_frames
    out += _shape("motion.times", m.times, (None,))
    if t == 0:
        out.append(Problem("motion.times", None, 0, "a motion needs at least one frame"))
        return out
    out += _shape("motion.offsets", m.offsets, (t, n, 3))
    out += _shape("motion.quats", m.quats, (t, n, 4))
    out += _shape("motion.scales", m.scales, (t, n, 3))
    out += _shape("motion.opacities", m.opacities, (t, n))
    if out:
        return out
    out += _finite("motion.times", m.times)
    step = np.diff(m.times)
    out += _first(~(step > 0), m.times[1:], "motion.times", "times must be strictly increasing")
    for name in ("offsets", "quats", "scales", "opacities"):
        arr = getattr(m, name)
        if arr is not None:
            flat = arr.reshape(t * n, arr.shape[-1]) if arr.ndim == 3 else arr.reshape(t * n)
            for p in _finite(f"motion.{name}", flat):
                out.append(Problem(p.attribute, divmod(p.index, n), p.value, p.message, p.count))
    if m.quats is not None:
        for p in _quat_checks("motion.quats", m.quats.reshape(-1, 4)):
            out.append(Problem(p.attribute, divmod(p.index, n), p.value, p.message, p.count))
    if m.scales is not None:
        for p in _first(m.scales.reshape(-1, 3) < 0, m.scales.reshape(-1, 3), "motion.scales", "σ must be ≥ 0"):
            out.append(Problem(p.attribute, divmod(p.index, n), p.value, p.message, p.count))
    if m.opacities is not None:
        for p in _opacity_checks("motion.opacities", m.opacities.reshape(-1)):
            out.append(Problem(p.attribute, divmod(p.index, n), p.value, p.message, p.count))
    return out


motion_problems = _motion_checks
"""Public name of the baked-motion checks: ``motion_problems(motion, n) -> list[Problem]``."""


def validate(asset: SplatAsset | Splats) -> list[Problem]:
    """Every problem found in an asset (or bare splats); an empty list means valid.

    Checks shapes, finite values, unit quaternions (within :data:`QUAT_NORM_TOLERANCE`), σ ≥ 0,
    α in [0, 1], strictly increasing frame times, and the metadata's colour space and fps.
    Each :class:`~animus3d_io.errors.Problem` names the attribute, the first index and its value.
    """
    if isinstance(asset, Splats):
        return _splat_checks("splats", asset, asset.count)
    n = asset.splats.count
    out = _splat_checks("splats", asset.splats, n)
    if asset.motion is not None:
        out += list(asset.motion.validate(n))
    md = asset.metadata
    if md.color_space not in COLOR_SPACES:
        out.append(Problem("metadata.color_space", None, md.color_space, f"must be one of {list(COLOR_SPACES)}"))
    if md.fps is not None and not (np.isfinite(md.fps) and md.fps > 0):
        out.append(Problem("metadata.fps", None, md.fps, "must be a positive number"))
    if not (np.isfinite(md.meters_per_unit) and md.meters_per_unit > 0):
        out.append(Problem("metadata.meters_per_unit", None, md.meters_per_unit, "must be a positive number"))
    if md.time_range is not None and not md.time_range[0] <= md.time_range[1]:
        out.append(Problem("metadata.time_range", None, list(md.time_range), "start must not exceed end"))
    return out


def ensure_valid(asset: SplatAsset | Splats, source: str | None = None) -> None:
    """Raise :class:`~animus3d_io.errors.ValidationError` if :func:`validate` finds any error."""
    problems = [p for p in validate(asset) if p.severity == "error"]
    if problems:
        raise ValidationError(problems, source)
