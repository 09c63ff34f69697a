"""Splat-aware checks of a USD file, then USD's own generic validators.

The generic ``pxr.UsdValidation`` validators know nothing about splats (a prim with zero
quaternions, α = 5 and 5 SH entries instead of 48 passes them all), so every splat prim is
checked here, at its default time and at every time sample:

=====================  ==========================================================  ========
class                  what                                                        severity
=====================  ==========================================================  ========
``count``              a per-splat array (orientations, scales, opacities, or      error
                       positions itself over time) whose length is not N
``sh-length``          SH coefficients not N·(d+1)², or degree not in 0..3         error
``quat``               zero or non-unit quaternions (|‖q‖−1| > QUAT_NORM_TOLERANCE)  error
``scale``              σ < 0                                                       error
``opacity``            α outside [0, 1]                                            error
``finite``             NaN or Inf in any per-splat array                           error
``extent``             extent missing; not covering the centres (at any sample);  error
                       not time-sampled while the splats move
``extent-radius``      extent covers the centres but not the 3σ ellipsoids         warning
``uniform-sampled``    time samples on a uniform attribute (SH degree, hints …)    error
``usdz``               packaging: first file not a layer, compression, 64-byte     error
                       alignment
``usd:<name>``         a finding of one of USD's generic validators                its own
=====================  ==========================================================  ========
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pxr import Sdf, Usd, UsdGeom, UsdValidation

from ...errors import FormatError, Problem
from ...validate import QUAT_NORM_TOLERANCE
from . import layout as L
from .geometry import splat_bounds
from .reader import _TYPES, open_stage, points_prims, splat_prims
from .usdz import package_problems
from .vtarrays import from_vt

EXTENT_RTOL = 1e-5
"""Relative slack (of the box size) when checking that an extent contains the splats."""


def _first(mask: npt.ArrayLike) -> int:
    return int(np.argwhere(mask)[0][0])


class _PrimChecker:
    def __init__(self, prim: Usd.Prim):
        self.prim = prim
        self.where = str(prim.GetPath())
        self.out: list[Problem] = []

    def add(self, attribute: str, index: Any, value: Any, message: str, count: int = 1, severity: str = "error"):
        self.out.append(Problem(f"{self.where}.{attribute}", index, value, message, count, severity))

    def attr(self, name: str) -> tuple[Usd.Attribute | None, str]:
        for attr_name, type_name in ((name, _TYPES[name][0]), (L.half_name(name), _TYPES[name][1])):
            a = self.prim.GetAttribute(attr_name)
            if a and a.HasAuthoredValue():
                return a, type_name
        return None, _TYPES[name][0]

    @staticmethod
    def times(attr: Usd.Attribute) -> list[Usd.TimeCode]:
        out = [Usd.TimeCode.Default()] if attr.Get(Usd.TimeCode.Default()) is not None else []
        return out + [Usd.TimeCode(c) for c in attr.GetTimeSamples()]

    @staticmethod
    def label(tc: Usd.TimeCode) -> str:
        return "default" if tc.IsDefault() else f"t={tc.GetValue():g}"

    def values(self, name: str) -> dict[str, np.ndarray]:
        attr, type_name = self.attr(name)
        if attr is None:
            return {}
        return {self.label(tc): np.asarray(from_vt(attr.Get(tc), type_name), np.float64) for tc in self.times(attr)}

    def run(self) -> list[Problem]:
        positions = self.values(L.POSITIONS)
        if not positions:
            self.add(L.POSITIONS, None, None, "missing: a splat prim needs positions (or positionsh)")
            return self.out
        n = next(iter(positions.values())).shape[0]
        arrays = {L.POSITIONS: positions}
        for name in (L.ORIENTATIONS, L.SCALES, L.OPACITIES):
            arrays[name] = self.values(name)
        for name, by_time in arrays.items():
            for label, arr in by_time.items():
                if arr.shape[0] != n:
                    self.add(
                        name,
                        label,
                        arr.shape[0],
                        f"{arr.shape[0]} entries, but N={n} (from positions); USD "
                        "holds instead of interpolating when sample lengths differ",
                    )
                    continue
                self._values(name, label, arr)
        self._sh(n)
        self._extent(arrays, n)
        self._uniform()
        return self.out

    def _values(self, name: str, label: str, arr: np.ndarray) -> None:
        if arr.shape[0] == 0:
            return
        finite = np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)
        if not finite.all():
            i = _first(~finite)
            self.add(name, (label, i), arr[i].tolist(), "not finite (NaN or Inf)", int((~finite).sum()))
        if name == L.ORIENTATIONS:
            norm = np.linalg.norm(arr, axis=1)
            zero = norm == 0
            if zero.any():
                self.add(name, (label, _first(zero)), arr[_first(zero)].tolist(), "zero quaternion", int(zero.sum()))
            bad = ~zero & np.isfinite(norm) & (np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE)
            if bad.any():
                i = _first(bad)
                message = f"not a unit quaternion (‖q‖ = {norm[i]:.6g}; tolerance {QUAT_NORM_TOLERANCE})"
                self.add(name, (label, i), arr[i].tolist(), message, int(bad.sum()))
        elif name == L.SCALES:
            neg = (arr < 0).any(axis=1)
            if neg.any():
                i = _first(neg)
                self.add(name, (label, i), arr[i].tolist(), "σ must be ≥ 0 (scales are linear σ)", int(neg.sum()))
        elif name == L.OPACITIES:
            out = (arr < 0) | (arr > 1)
            if out.any():
                i = _first(out)
                self.add(name, (label, i), float(arr[i]), "α must be in [0, 1] (opacities are linear)", int(out.sum()))

    def _sh(self, n: int) -> None:
        deg_attr = self.prim.GetAttribute(L.SH_DEGREE)
        degree = deg_attr.Get() if deg_attr else None
        degree = 3 if degree is None else int(degree)
        if degree not in (0, 1, 2, 3):
            self.add(L.SH_DEGREE, None, degree, "SH degree must be 0, 1, 2 or 3")
            return
        attr, type_name = self.attr(L.SH_COEFFS)
        if attr is None:
            return
        k = (degree + 1) ** 2
        for tc in self.times(attr):
            count = len(attr.Get(tc))
            if count != n * k:
                self.add(
                    attr.GetName(),
                    self.label(tc),
                    count,
                    f"{count} coefficients, but N·(d+1)² = {n}·{k} = {n * k} (degree {degree})",
                )

    def _extent(self, arrays: dict[str, dict[str, np.ndarray]], n: int) -> None:
        attr = self.prim.GetAttribute(L.EXTENT)
        if not attr or not attr.HasAuthoredValue():
            self.add(L.EXTENT, None, None, "missing: without an authored extent, bounding boxes of the prim are empty")
            return
        pos_attr, _ = self.attr(L.POSITIONS)
        if pos_attr is None:  # run() reported missing positions and returned before checking the extent
            return
        if pos_attr.GetNumTimeSamples() > 0 and attr.GetNumTimeSamples() == 0:
            self.add(L.EXTENT, None, None, "positions are time-sampled but the extent is not; author it per sample")
        if n == 0:
            return
        codes = {"default": Usd.TimeCode.Default()}
        codes.update({f"t={c:g}": Usd.TimeCode(c) for c in pos_attr.GetTimeSamples()})
        for label, tc in codes.items():
            value = attr.Get(tc)
            if value is None or len(value) != 2:
                self.add(L.EXTENT, label, None if value is None else len(value), "extent must hold two points")
                continue
            ext = np.asarray(value, np.float64)
            pos = self._at(arrays[L.POSITIONS], label, L.POSITIONS, tc)
            if pos is None or pos.shape[0] != n or not np.isfinite(pos).all():
                continue
            slack = EXTENT_RTOL * max(1.0, float(np.abs(ext).max()))
            lo, hi = pos.min(axis=0), pos.max(axis=0)
            if (lo < ext[0] - slack).any() or (hi > ext[1] + slack).any():
                self.add(
                    L.EXTENT,
                    label,
                    ext.tolist(),
                    f"too small: does not contain the splat centres {[lo.tolist(), hi.tolist()]}",
                )
                continue
            quats = self._at(arrays[L.ORIENTATIONS], label, L.ORIENTATIONS, tc)
            scales = self._at(arrays[L.SCALES], label, L.SCALES, tc)
            quats = np.tile([1.0, 0, 0, 0], (n, 1)) if quats is None else quats
            scales = np.ones((n, 3)) if scales is None else scales
            if quats.shape[0] != n or scales.shape[0] != n:
                continue
            if not (np.isfinite(quats).all() and np.isfinite(scales).all()):
                continue
            norm = np.linalg.norm(quats, axis=1)
            if (norm == 0).any():
                continue
            bounds = splat_bounds(pos, quats, scales)
            if (bounds[0] < ext[0] - slack).any() or (bounds[1] > ext[1] + slack).any():
                self.add(
                    L.EXTENT,
                    label,
                    ext.tolist(),
                    f"does not contain the splats' 3σ ellipsoids {bounds.tolist()} (only their centres)",
                    severity="warning",
                )

    def _at(self, by_time: dict[str, np.ndarray], label: str, name: str, tc: Usd.TimeCode) -> np.ndarray | None:
        if label in by_time:
            return by_time[label]
        attr, type_name = self.attr(name)
        if attr is None:
            return None
        value = attr.Get(tc)
        return None if value is None else np.asarray(from_vt(value, type_name), np.float64)

    def _uniform(self) -> None:
        for attr in self.prim.GetAttributes():
            uniform = attr.GetVariability() == Sdf.VariabilityUniform or attr.GetName() in L.UNIFORM_SPLAT_ATTRIBUTES
            if uniform and attr.GetNumTimeSamples() > 0:
                self.add(
                    attr.GetName(),
                    None,
                    list(attr.GetTimeSamples())[:4],
                    f"uniform attribute has {attr.GetNumTimeSamples()} time samples (must not vary over time)",
                )


def _points_checks(prim: Usd.Prim) -> list[Problem]:
    out: list[Problem] = []
    pts = UsdGeom.Points(prim)
    attr = pts.GetPointsAttr()
    if not attr or not attr.HasValue():
        return out
    times = [Usd.TimeCode.Default()] + [Usd.TimeCode(c) for c in attr.GetTimeSamples()]
    lengths = {("default" if t.IsDefault() else f"t={t.GetValue():g}"): len(attr.Get(t) or []) for t in times}
    n = next(iter(lengths.values()))
    for label, count in lengths.items():
        if count != n:
            out.append(
                Problem(
                    f"{prim.GetPath()}.points",
                    label,
                    count,
                    f"{count} points, but {n} at the default time; USD holds instead of interpolating",
                )
            )
    return out


def usd_validation_problems(stage: Usd.Stage) -> list[Problem]:
    """Findings of every generic validator registered in ``pxr.UsdValidation``."""
    registry = UsdValidation.ValidationRegistry()
    validators = registry.GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(stage)
    out: list[Problem] = []
    for err in errors:
        if err.HasNoError():
            continue
        kind = err.GetType()
        severity = "error" if kind == UsdValidation.ValidationErrorType.Error else "warning"
        sites = [str(s.GetPrim().GetPath()) if s.GetPrim() else "" for s in err.GetSites()]
        out.append(
            Problem(
                f"usd:{err.GetIdentifier()}", sites[0] if sites else None, None, err.GetMessage(), severity=severity
            )
        )
    return out


def splat_problems(stage: Usd.Stage) -> list[Problem]:
    """Our splat-aware checks of every splat prim (and the Points prims' counts over time)."""
    out: list[Problem] = []
    for prim in splat_prims(stage):
        out += _PrimChecker(prim).run()
    for prim in points_prims(stage):
        out += _points_checks(prim)
    return out


def validate_file(path: Path, generic: bool = True) -> list[Problem]:
    """Every problem found in a USD file: packaging (usdz), splat-aware checks, generic validators.

    Args:
        path: the file.
        generic: also run ``pxr.UsdValidation``'s validators.

    Returns:
        Problems; an empty list means the file is clean. A file that USD cannot open gives one
        error problem.
    """
    path = Path(path)
    out: list[Problem] = []
    if path.suffix.lower() == ".usdz":
        out += package_problems(path)
    try:
        stage = open_stage(path)
    except FormatError as exc:
        return out + [Problem(str(path), None, None, exc.reason)]
    prims = splat_prims(stage)
    if not prims and not points_prims(stage):
        out.append(Problem(str(path), None, None, "no ParticleField3DGaussianSplat (or Points) prim in the stage"))
    out += splat_problems(stage)
    if generic:
        out += usd_validation_problems(stage)
    return out
