"""The value checks of the readers whose files store activated (linear) splat values: USD and glTF.

The PLY reader checks raw values while it decodes them (:mod:`.ply_rows`); a reader that gets
σ, α and quaternions as they are used applies the same rules here, so that no reader hands back
an asset :func:`animus3d_io.validate` would refuse:

=============  ================================================================
``finite``     no NaN or ±Inf (positions, SH, morph offsets)
``quat``       finite and not zero (a zero quaternion holds no rotation)
``scale``      finite and σ ≥ 0
``opacity``    α in [0, 1] (NaN fails too)
=============  ================================================================

Each check is one or two reductions over the array; only a failing one locates the first bad row.
The error names the file, the element (a USD prim, a glTF mesh), the row, the attribute and the value,
e.g. ``walk.usda: element '/Asset/Splats': row 4: property 'positions': value [nan, 0.0, 0.0]: at time
code 3: not finite (NaN or Inf; 2 splats in all)``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..activations import normalize_quats
from ..asset import COLOR_SPACES, Metadata
from ..errors import FormatError

MESSAGES = {
    "finite": "not finite: NaN or Inf",
    "quat": "zero or not finite: a quaternion must be a non-zero rotation",
    "scale": "σ must be finite and ≥ 0 (scales are linear)",
    "opacity": "α must be in [0, 1] (opacities are linear)",
}
"""What each kind of check says about a value that fails it."""

MAX_FPS = 10_000.0
"""Largest frame rate a file may record (``schemas/*.json`` say the same)."""
MAX_METERS_PER_UNIT = 1e6
"""Largest metres per unit a file may record."""
MAX_SECONDS = 1e9
"""Largest magnitude of a time in seconds (about 32 years)."""


def _bad_rows(values: np.ndarray, kind: str) -> np.ndarray:
    """``[N]`` True where a row fails ``kind`` (the exact, slower pass)."""
    rows = values.reshape(values.shape[0], -1)
    finite = np.isfinite(rows).all(axis=1)
    if kind == "finite":
        return ~finite
    if kind == "quat":
        return ~finite | ~(np.abs(rows).max(axis=1, initial=0.0) > 0)
    if kind == "scale":
        return ~finite | (rows < 0).any(axis=1)
    if kind == "opacity":
        return ~np.asarray(((rows >= 0) & (rows <= 1)).all(axis=1))
    raise ValueError(f"unknown check {kind!r}; known: {sorted(MESSAGES)}")


def _passes(values: np.ndarray, kind: str) -> bool:
    """True when every value passes ``kind``, from min and max alone (NaN fails every comparison)."""
    lo, hi = values.min(), values.max()
    if kind == "opacity":
        return bool(lo >= 0 and hi <= 1)
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return False
    if kind == "scale":
        return bool(lo >= 0)
    if kind == "quat":
        return bool(np.einsum("ij,ij->i", values, values).min() > 0)
    return True


def check_values(
    values: np.ndarray, kind: str, *, path: str | Path | None, element: str | None, attribute: str, at: str = ""
) -> None:
    """Refuse ``values`` (``[N, …]``, one row per splat) unless every row passes ``kind``.

    Args:
        values: the array, as read.
        kind: ``"finite"``, ``"quat"`` (``[N, 4]``), ``"scale"`` or ``"opacity"``.
        path: the file.
        element: the prim, mesh or element.
        attribute: the file's own name of the attribute (``orientations``, ``KHR_gaussian_splatting:SCALE``).
        at: when, for time-varying values (``"time code 3"``, ``"frame 2"``), or empty.

    Raises:
        FormatError: at the first failing row, with its value, the message of :data:`MESSAGES` and the
            number of failing rows.
    """
    if values.size == 0 or _passes(values, kind):
        return
    bad = _bad_rows(values, kind)
    if not bad.any():
        return
    row = int(np.argmax(bad))
    value = values[row]
    where = f"at {at}: " if at else ""
    count = int(bad.sum())
    raise FormatError(
        f"{where}{MESSAGES[kind]} ({count} splat{'' if count == 1 else 's'} in all)",
        path=path,
        element=element,
        index=row,
        attribute=attribute,
        value=value.tolist() if value.ndim else float(value),
    )


def unit_quats(
    wxyz: np.ndarray, *, path: str | Path | None, element: str | None, attribute: str, at: str = ""
) -> np.ndarray:
    """``[N, 4]`` float32 quaternions that :func:`animus3d_io.validate` accepts as unit.

    Those within :data:`~animus3d_io.validate.QUAT_NORM_TOLERANCE` of unit length (half floats
    included) are kept bit for bit; the others are normalised in float64, as the PLY and glTF
    readers do.

    Raises:
        FormatError: a zero or non-finite quaternion (see :func:`check_values`).
    """
    from ..validate import QUAT_NORM_TOLERANCE

    q = np.asarray(wxyz, np.float32)
    check_values(q, "quat", path=path, element=element, attribute=attribute, at=at)
    norm = np.sqrt(np.einsum("ij,ij->i", q, q, dtype=np.float64))
    off = np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE
    if not off.any():
        return q
    out = q.copy()
    out[off], _ = normalize_quats(q[off])
    return out


def check_metadata(
    md: Metadata, *, path: str | Path | None, element: str | None = None, attribute: str = "metadata"
) -> Metadata:
    """``md`` when its fps, time range, units and colour space are valid (what :func:`animus3d_io.validate` asks).

    Raises:
        FormatError: naming the field (``metadata.fps`` …) and its value.
    """
    tr = md.time_range
    problems = [
        ("fps", md.fps, md.fps is None or 0 < md.fps <= MAX_FPS, f"must be a number in (0, {MAX_FPS:g}]"),
        (
            "meters_per_unit",
            md.meters_per_unit,
            0 < md.meters_per_unit <= MAX_METERS_PER_UNIT,
            f"must be a number in (0, {MAX_METERS_PER_UNIT:g}]",
        ),
        (
            "time_range",
            None if tr is None else list(tr),
            tr is None or (-MAX_SECONDS <= tr[0] <= tr[1] <= MAX_SECONDS),
            "must be two times in seconds, start ≤ end",
        ),
        ("color_space", md.color_space, md.color_space in COLOR_SPACES, f"must be one of {list(COLOR_SPACES)}"),
    ]
    for name, value, ok, message in problems:
        if not ok:
            raise FormatError(
                message, path=path, element=element, attribute=f"{attribute}.{name}", value=value, has_value=True
            )
    return md
