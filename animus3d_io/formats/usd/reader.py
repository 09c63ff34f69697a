"""Read a ``ParticleField3DGaussianSplat`` prim (ours or any other tool's) into a SplatAsset.

- The canonical splats are the attributes' default values (else their first time sample).
- The union of the per-splat attributes' time codes becomes the baked frames; an attribute
  with time samples becomes an animated attribute of :class:`~animus3d_io.motion.BakedMotion`.
  Times are ``code / timeCodesPerSecond``, or exactly the ``animus3d:times`` we wrote.
- Float attributes are preferred over their half twins (``positionsh`` …) when both exist.
- Refused with a located :class:`~animus3d_io.errors.FormatError`: a per-splat array whose
  length differs from N at any time, an SH array whose length is not N·(d+1)², an SH degree
  outside 0..3 or with time samples, time-sampled SH coefficients.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from pxr import Gf, Tf, Usd, UsdGeom

from ...asset import Metadata, SplatAsset
from ...errors import FormatError
from ...frame import CoordinateFrame
from ...motion import BakedMotion
from ...splats import Splats
from ..usd_options import UsdReadOptions
from . import layout as L
from .fallback import read_points
from .field_schema import has_field, read_field
from .vtarrays import from_vt

_TYPES = {
    L.POSITIONS: ("point3f[]", "point3h[]"),
    L.ORIENTATIONS: ("quatf[]", "quath[]"),
    L.SCALES: ("float3[]", "half3[]"),
    L.OPACITIES: ("float[]", "half[]"),
    L.SH_COEFFS: ("float3[]", "half3[]"),
}


def open_stage(path: Path) -> Usd.Stage:
    """Open ``path`` read-only, turning USD's errors into a located FormatError."""
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        raise FormatError(f"USD cannot open the file ({str(exc).strip().splitlines()[-1]})", path=path) from exc
    if stage is None:
        raise FormatError("USD cannot open the file", path=path)
    return stage


def splat_prims(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every ParticleField3DGaussianSplat prim, in traversal order."""
    return [p for p in stage.Traverse() if p.GetTypeName() == L.SPLAT_TYPE]


def points_prims(stage: Usd.Stage) -> list[Usd.Prim]:
    """Every UsdGeomPoints prim, in traversal order."""
    return [p for p in stage.Traverse() if p.GetTypeName() == L.POINTS_TYPE]


def stage_frame(stage: Usd.Stage) -> CoordinateFrame:
    """RUB for a Y-up stage, RFU for a Z-up one."""
    return CoordinateFrame("RFU" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "RUB")


def choose_prim(stage: Usd.Stage, path: Path, prim_path: str | None) -> Usd.Prim:
    """The prim to read: ``prim_path``, else the first splat prim (under the default prim first),
    else the first Points prim.

    Raises:
        FormatError: ``prim_path`` names nothing readable, or the file has no splat or Points prim.
    """
    if prim_path is not None:
        prim = stage.GetPrimAtPath(prim_path)
        if not prim or prim.GetTypeName() not in (L.SPLAT_TYPE, L.POINTS_TYPE):
            known = [str(p.GetPath()) for p in splat_prims(stage)]
            raise FormatError(f"no ParticleField3DGaussianSplat or Points prim there; splat prims: {known}",
                              path=path, element=prim_path)
        return prim
    prims = splat_prims(stage)
    if prims:
        default = stage.GetDefaultPrim()
        if default:
            under = [p for p in prims if p.GetPath().HasPrefix(default.GetPath())]
            prims = under + [p for p in prims if p not in under]
        if len(prims) > 1:
            warnings.warn(f"{path}: {len(prims)} splat prims ({', '.join(str(p.GetPath()) for p in prims)}); "
                          f"reading {prims[0].GetPath()} (pass prim_path=… to choose)", stacklevel=4)
        return prims[0]
    points = points_prims(stage)
    if points:
        return points[0]
    raise FormatError("the stage has no ParticleField3DGaussianSplat prim (and no UsdGeomPoints prim)", path=path)


class _Attr:
    """One per-splat attribute: the float or half twin that holds data, with its samples."""

    def __init__(self, prim: Usd.Prim, name: str):
        self.name = name
        self.attr = None
        self.type_name = _TYPES[name][0]
        for attr_name, type_name in ((name, _TYPES[name][0]), (L.half_name(name), _TYPES[name][1])):
            attr = prim.GetAttribute(attr_name)
            if attr and attr.HasAuthoredValue():
                self.attr, self.type_name, self.name = attr, type_name, attr_name
                break
        self.codes: list[float] = [] if self.attr is None else list(self.attr.GetTimeSamples())
        self.has_default = self.attr is not None and self.attr.Get(Usd.TimeCode.Default()) is not None

    @property
    def present(self) -> bool:
        return self.attr is not None

    def value(self, time: Usd.TimeCode) -> np.ndarray:
        return np.asarray(from_vt(self.attr.Get(time), self.type_name), np.float32)

    def canonical(self) -> np.ndarray:
        return self.value(Usd.TimeCode.Default() if self.has_default or not self.codes else Usd.TimeCode(self.codes[0]))


def _check_count(array: np.ndarray, n: int, attr: _Attr, where: str, path: Path, code: Any) -> None:
    if array.shape[0] != n:
        at = "the default time" if code is None else f"time code {code}"
        raise FormatError(f"at {at}: {array.shape[0]} entries, but positions holds N={n}",
                          path=path, element=where, attribute=attr.name, value=array.shape[0])


def _sh_degree(prim: Usd.Prim, where: str, path: Path) -> int:
    attr = prim.GetAttribute(L.SH_DEGREE)
    if attr and attr.GetNumTimeSamples() > 0:
        raise FormatError(f"the SH degree is uniform but has {attr.GetNumTimeSamples()} time samples",
                          path=path, element=where, attribute=L.SH_DEGREE, value=list(attr.GetTimeSamples())[:4])
    degree = attr.Get() if attr else None
    if degree is None:
        degree = 3  # the schema's fallback
    if int(degree) not in (0, 1, 2, 3):
        raise FormatError("SH degree must be 0, 1, 2 or 3", path=path, element=where, attribute=L.SH_DEGREE,
                          value=int(degree))
    return int(degree)


def _read_sh(prim: Usd.Prim, n: int, where: str, path: Path) -> np.ndarray:
    sh_attr = _Attr(prim, L.SH_COEFFS)
    if not sh_attr.present:
        return np.zeros((n, 1, 3), np.float32)  # the schema's fallback: DC of (0.5, 0.5, 0.5)
    degree = _sh_degree(prim, where, path)
    if sh_attr.codes:
        raise FormatError("time-sampled SH coefficients are not supported (the asset shares SH over time)",
                          path=path, element=where, attribute=sh_attr.name, value=sh_attr.codes[:4])
    k = (degree + 1) ** 2
    flat = sh_attr.canonical()
    if flat.shape[0] != n * k:
        raise FormatError(f"SH array holds {flat.shape[0]} coefficients; N·(d+1)² = {n}·{k} = {n * k} "
                          f"for N={n} and degree {degree}", path=path, element=where, attribute=sh_attr.name,
                          value=flat.shape[0])
    return flat.reshape(n, k, 3)


def _read_extras(prim: Usd.Prim, n: int, where: str, path: Path) -> dict[str, np.ndarray]:
    extras: dict[str, np.ndarray] = {}
    for attr in prim.GetAttributes():
        full = attr.GetName()
        if not full.startswith(L.EXTRAS_PREFIX):
            continue
        name = str(attr.GetCustomDataByKey(L.KEY_NAME) or full[len(L.EXTRAS_PREFIX):])
        dtype = np.dtype(str(attr.GetCustomDataByKey(L.KEY_DTYPE) or "<f4"))
        shape_value = attr.GetCustomDataByKey(L.KEY_SHAPE)
        type_name = str(attr.GetTypeName())
        flat = np.asarray(from_vt(attr.Get(), type_name))
        if type_name == "uchar[]" and dtype != np.uint8:
            flat = np.frombuffer(flat.tobytes(), dtype)
        shape = tuple(int(s) for s in shape_value) if shape_value is not None else (flat.size,)
        if int(np.prod(shape)) != flat.size or (shape and shape[0] != n):
            raise FormatError(f"holds {flat.size} values, which does not fit its recorded shape {list(shape)} "
                              f"with N={n}", path=path, element=where, attribute=full, value=flat.size)
        extras[name] = np.array(flat, dtype=dtype).reshape(shape)
    return extras


def _our_info(prim: Usd.Prim) -> dict[str, Any]:
    info = prim.GetCustomDataByKey(L.NAMESPACE)
    return dict(info) if isinstance(info, dict) else {}


def _times(prim: Usd.Prim, codes: list[float], tcps: float) -> np.ndarray:
    times = np.asarray(codes, np.float64) / tcps
    attr = prim.GetAttribute(L.TIMES_ATTR)
    if attr and attr.HasAuthoredValue():
        exact = np.asarray(attr.Get(), np.float64)
        if exact.shape == times.shape and np.allclose(exact * tcps, codes, rtol=1e-9, atol=1e-9):
            return exact
    return times


def _metadata(stage: Usd.Stage, prim: Usd.Prim, info: dict[str, Any], animated: bool, source: Path) -> Metadata:
    frame = stage_frame(stage)
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    stored = info.get("metadata")
    if stored:
        try:
            md = Metadata.from_json(json.loads(stored))
        except (ValueError, TypeError) as exc:
            raise FormatError(f"our metadata JSON is unreadable ({exc})", path=source, element=str(prim.GetPath()),
                              attribute=f"customData:{L.NAMESPACE}:metadata", value=str(stored)[:60]) from exc
        keep_frame = md.frame.up_axis == frame.up_axis
        return md.replace(frame=md.frame if keep_frame else frame, meters_per_unit=mpu)
    name = prim.GetParent().GetName() if prim.GetParent() and not prim.GetParent().IsPseudoRoot() else prim.GetName()
    fps = float(stage.GetTimeCodesPerSecond()) if animated else None
    return Metadata(name=name, fps=fps, frame=frame, meters_per_unit=mpu,
                    provenance={"source": str(source.name), "prim": str(prim.GetPath())})


def _read_splat_prim(prim: Usd.Prim, path: Path) -> tuple[Splats, BakedMotion | None]:
    where = str(prim.GetPath())
    attrs = {name: _Attr(prim, name) for name in L.PER_SPLAT}
    pos = attrs[L.POSITIONS]
    if not pos.present:
        raise FormatError("the splat prim has no positions (nor positionsh)", path=path, element=where,
                          attribute=L.POSITIONS)
    means = pos.canonical()
    n = means.shape[0]
    values: dict[str, np.ndarray] = {L.POSITIONS: means}
    defaults = {
        L.ORIENTATIONS: np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
        L.SCALES: np.ones((n, 3), np.float32),
        L.OPACITIES: np.ones(n, np.float32),
    }
    for name, fallback_value in defaults.items():
        values[name] = attrs[name].canonical() if attrs[name].present else fallback_value
        _check_count(values[name], n, attrs[name], where, path, None)
    splats = Splats(
        means=values[L.POSITIONS], quats=values[L.ORIENTATIONS], scales=values[L.SCALES],
        opacities=values[L.OPACITIES], sh=_read_sh(prim, n, where, path), extras=_read_extras(prim, n, where, path),
    )
    codes = sorted({c for a in attrs.values() for c in a.codes})
    if not codes:
        return splats, None
    per_frame: dict[str, list[np.ndarray]] = {name: [] for name, a in attrs.items() if a.codes}
    for a in attrs.values():  # every authored sample must hold N entries
        for code in a.codes:
            _check_count(a.value(Usd.TimeCode(code)), n, a, where, path, code)
    for code in codes:
        for name in per_frame:
            per_frame[name].append(attrs[name].value(Usd.TimeCode(code)))
    offsets = (np.stack(per_frame[L.POSITIONS]).astype(np.float64) - splats.means.astype(np.float64)[None]
               if L.POSITIONS in per_frame else np.zeros((len(codes), n, 3)))
    motion = BakedMotion(
        times=np.asarray(codes, np.float64),
        offsets=offsets,
        quats=np.stack(per_frame[L.ORIENTATIONS]) if L.ORIENTATIONS in per_frame else None,
        scales=np.stack(per_frame[L.SCALES]) if L.SCALES in per_frame else None,
        opacities=np.stack(per_frame[L.OPACITIES]) if L.OPACITIES in per_frame else None,
    )
    return splats, motion


def _world_matrix(prim: Usd.Prim) -> np.ndarray | None:
    """``[4, 4]`` column-vector local-to-world matrix, or None when it is the identity."""
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()) if prim.IsA(UsdGeom.Xformable) \
        else Gf.Matrix4d(1.0)
    arr = np.array(m, dtype=np.float64).T  # USD matrices act on row vectors
    return None if np.allclose(arr, np.eye(4), atol=0.0) else arr


def _time_varying_xform(prim: Usd.Prim) -> bool:
    p = prim
    while p and not p.IsPseudoRoot():
        if p.IsA(UsdGeom.Xformable) and UsdGeom.Xformable(p).TransformMightBeTimeVarying():
            return True
        p = p.GetParent()
    return False


def read(path: Path, prim_path: str | None = None, bake_xform: bool = False) -> SplatAsset:
    """Read the splat prim of a USD file.

    Args:
        path: a ``.usda``, ``.usdc``, ``.usd`` or ``.usdz`` file.
        prim_path: which splat prim to read (see ``animus3d info`` for the list); by default the
            first one under the default prim, else the first one anywhere, else a Points prim.
        bake_xform: apply the prim's local-to-world transform (a similarity) to the splats; by
            default a non-identity transform is ignored with a warning.

    Returns:
        The asset. Its frame is RUB for a Y-up stage and RFU for a Z-up one (or the exact frame
        code we recorded, when its up axis agrees with the stage).

    Raises:
        OptionError: an option value that does not fit (see :class:`~animus3d_io.formats.usd_options.UsdReadOptions`).
        FormatError: the file breaks one of the rules in the module docstring.
    """
    path = Path(path)
    opts = UsdReadOptions.parse({"prim_path": prim_path, "bake_xform": bake_xform}, path=path)
    prim_path, bake_xform = opts.prim_path, opts.bake_xform
    stage = open_stage(path)
    prim = choose_prim(stage, path, prim_path)
    info = _our_info(prim)
    tcps = float(stage.GetTimeCodesPerSecond()) or 24.0
    if prim.GetTypeName() == L.POINTS_TYPE:
        color_space = "srgb_rec709_display"
        splats, motion, codes = read_points(prim, color_space, str(path))
        if motion is not None:
            motion = BakedMotion(times=np.asarray(codes, np.float64) / tcps, offsets=motion.offsets,
                                 scales=motion.scales, opacities=motion.opacities)
        metadata = _metadata(stage, prim, {}, motion is not None, path)
        return SplatAsset(splats=splats, motion=motion, metadata=metadata)
    splats, motion = _read_splat_prim(prim, path)
    if motion is not None:
        motion = BakedMotion(times=_times(prim, list(motion.times), tcps), offsets=motion.offsets,
                             quats=motion.quats, scales=motion.scales, opacities=motion.opacities)
    metadata = _metadata(stage, prim, info, motion is not None, path)
    result_motion: Any = motion
    if has_field(prim):
        result_motion = read_field(prim, motion, str(path))
    asset = SplatAsset(splats=splats, motion=result_motion, metadata=metadata)
    matrix = _world_matrix(prim)
    if matrix is not None:
        if not bake_xform:
            warnings.warn(f"{path}: {prim.GetPath()} has a non-identity parent transform, which is ignored "
                          "(pass bake_xform=True to apply it)", stacklevel=3)
        else:
            if _time_varying_xform(prim):
                raise FormatError("the transform is time-varying; bake_xform applies only a fixed transform",
                                  path=path, element=str(prim.GetPath()), attribute="xformOpOrder")
            from ...transforms import transform_asset

            try:
                asset = transform_asset(asset, matrix)
            except ValueError as exc:
                raise FormatError(f"cannot bake the transform: {exc}", path=path, element=str(prim.GetPath()),
                                  attribute="xformOpOrder", value=matrix.round(6).tolist()) from exc
    return asset


def describe(path: Path) -> dict[str, str]:
    """Lines for ``animus3d info``: the splat prims (path, N, samples), stage timing and extras."""
    path = Path(path)
    stage = open_stage(path)
    out: dict[str, str] = {}
    prims = splat_prims(stage)
    for i, prim in enumerate(prims):
        pos = _Attr(prim, L.POSITIONS)
        n = 0 if not pos.present else int(pos.canonical().shape[0])
        degree = prim.GetAttribute(L.SH_DEGREE).Get() if prim.GetAttribute(L.SH_DEGREE) else None
        animated = sorted({a.name for a in (_Attr(prim, nm) for nm in L.PER_SPLAT) if a.codes})
        extra = " + motion field" if has_field(prim) else ""
        precision = "half" if pos.name.endswith(L.HALF_SUFFIX) else "float"
        out[f"usd splat prim {i}"] = (f"{prim.GetPath()}: N={n}, SH degree {degree}, {precision}, "
                                      f"time-sampled: {', '.join(animated) or 'none'}{extra}")
    if not prims:
        out["usd splat prims"] = "none"
    pts = points_prims(stage)
    out["usd points prims"] = ", ".join(str(p.GetPath()) for p in pts) or "none"
    up = UsdGeom.GetStageUpAxis(stage)
    out["usd stage"] = (f"upAxis {up}, metersPerUnit {UsdGeom.GetStageMetersPerUnit(stage)}, "
                        f"timeCodesPerSecond {stage.GetTimeCodesPerSecond()}, "
                        f"time codes {stage.GetStartTimeCode()}..{stage.GetEndTimeCode()}")
    default = stage.GetDefaultPrim()
    out["usd default prim"] = str(default.GetPath()) if default else "none"
    return out
