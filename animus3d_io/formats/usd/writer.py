"""Write a :class:`~animus3d_io.asset.SplatAsset` as a USD stage (usda, usdc or usdz).

See :mod:`animus3d_io.formats.usd.layout` for the layout and ``docs/formats/usd.md`` for the
rules: one ``ParticleField3DGaussianSplat`` under the default prim, the canonical splats as
default values, one time sample per baked frame (at time code ``t · 24``) on every attribute that
the motion changes, ``extent`` (3σ) at the default time and at every sample, and a
``UsdGeomPoints`` fallback that only USD builds without the splat schema see.
"""

from __future__ import annotations

import errno
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from pxr import Sdf, Tf, Usd, UsdGeom, UsdVol, Vt

from ..._version import __version__
from ...asset import SplatAsset
from ...atomic import SaveError, Stage
from ...errors import FormatError
from ...field import field_view
from ...splats import Splats
from ..usd_options import UsdWriteOptions
from . import layout as L
from .fallback import link_fallback, write_fallback
from .field_schema import write_field
from .geometry import ellipsoid_half_extents, extent_f32
from .usdz import full_disk_code, tf_message, write_usdz
from .vtarrays import EXTRA_TYPES, SDF_TYPES, to_vt

HALF_MAX = 65504.0
WHOLE_CODE_TOL = 1e-6
"""A first or last time code this close to an integer is used as the stage's start or end as it is."""


def _writer_name() -> str:
    return f"animus3d_io {__version__}"


def target_frame(code: str, up_axis: str | None) -> str:
    """The frame we write: the asset's own when it is RUB (Y-up) or RFU (Z-up), else RUB.

    Args:
        code: the asset's frame code.
        up_axis: None (keep RUB/RFU, convert anything else to RUB), ``"Y"`` (RUB) or ``"Z"`` (RFU).
    """
    if up_axis is None:
        return code if code in ("RUB", "RFU") else "RUB"
    key = str(up_axis).upper()
    if key not in ("Y", "Z"):
        raise ValueError(f"up_axis {up_axis!r}: must be None, 'Y' or 'Z'")
    return "RUB" if key == "Y" else "RFU"


def prepare_asset(asset: SplatAsset, up_axis: str | None) -> SplatAsset:
    """The asset in the frame it will be written in (rotating positions, quaternions and SH)."""
    target = target_frame(asset.metadata.frame.code, up_axis)
    if target == asset.metadata.frame.code:
        return asset
    from ...transforms import convert_frame

    return convert_frame(asset, target)


def _check_half(name: str, array: np.ndarray, path: Path) -> None:
    big = np.abs(np.asarray(array, np.float64)) > HALF_MAX
    if big.any():
        i = int(np.argwhere(big)[0][0])
        raise FormatError(
            f"|value| exceeds {HALF_MAX}, the largest half-precision number; write with half=False",
            path=path,
            attribute=name,
            index=i,
            value=np.asarray(array).reshape(len(array), -1)[i].tolist(),
        )


class _SplatPrimWriter:
    """Authors one splat prim: value types by precision, defaults and time samples."""

    def __init__(self, prim: UsdVol.ParticleField3DGaussianSplat, half: bool, path: Path):
        self.prim = prim
        self.half = half
        self.path = path
        suffix = "h" if half else "f"
        self.types = {
            L.POSITIONS: f"point3{suffix}[]",
            L.ORIENTATIONS: f"quat{suffix}[]",
            L.SCALES: "half3[]" if half else "float3[]",
            L.OPACITIES: "half[]" if half else "float[]",
            L.SH_COEFFS: "half3[]" if half else "float3[]",
        }
        create = {
            L.POSITIONS: (prim.CreatePositionsAttr, prim.CreatePositionshAttr),
            L.ORIENTATIONS: (prim.CreateOrientationsAttr, prim.CreateOrientationshAttr),
            L.SCALES: (prim.CreateScalesAttr, prim.CreateScaleshAttr),
            L.OPACITIES: (prim.CreateOpacitiesAttr, prim.CreateOpacitieshAttr),
            L.SH_COEFFS: (
                prim.CreateRadianceSphericalHarmonicsCoefficientsAttr,
                prim.CreateRadianceSphericalHarmonicsCoefficientshAttr,
            ),
        }
        self.attrs = {name: fns[1 if half else 0]() for name, fns in create.items()}

    def stored(self, array: np.ndarray) -> np.ndarray:
        """The values as a reader will see them (rounded to half when writing half)."""
        return np.asarray(array, np.float16).astype(np.float32) if self.half else array

    def sh_primvar(self, degree: int) -> None:
        """Mark the SH array as OpenUSD's reference converter (``py3dgsPlyToUsd.py``) does: a ``vertex``
        primvar with ``elementSize`` (d+1)², the coefficients of one splat."""
        primvar = UsdGeom.Primvar(self.attrs[L.SH_COEFFS])
        primvar.SetInterpolation(UsdGeom.Tokens.vertex)
        primvar.SetElementSize(L.sh_element_size(degree))

    def set(self, name: str, array: np.ndarray, time: Usd.TimeCode | None = None) -> None:
        if self.half:
            _check_half(name + "h", array, self.path)
        value = to_vt(self.types[name], array)
        if time is None:
            self.attrs[name].Set(value)
        else:
            self.attrs[name].Set(value, time)


def _extent_value(positions: np.ndarray, half_extents: np.ndarray) -> Any:
    if positions.shape[0] == 0:
        return to_vt("float3[]", np.zeros((2, 3), np.float32))
    p = positions.astype(np.float64)
    bounds = np.stack([(p - half_extents).min(axis=0), (p + half_extents).max(axis=0)])
    return to_vt("float3[]", extent_f32(bounds))


def _write_extras(prim: Usd.Prim, extras: dict[str, np.ndarray]) -> None:
    used: set[str] = set()
    for name, array in extras.items():
        array = np.asarray(array)
        ident = L.identifier(name, fallback="extra")
        while ident in used:
            ident += "_"
        used.add(ident)
        type_name = EXTRA_TYPES.get(array.dtype)
        data = array.reshape(-1)
        if type_name is None:  # any other dtype: its bytes, exactly
            type_name = "uchar[]"
            data = np.frombuffer(np.ascontiguousarray(array).tobytes(), np.uint8)
        attr = prim.CreateAttribute(L.EXTRAS_PREFIX + ident, SDF_TYPES[type_name], True, Sdf.VariabilityVarying)
        attr.Set(to_vt(type_name, data))
        attr.SetCustomDataByKey(L.KEY_NAME, name)
        attr.SetCustomDataByKey(L.KEY_SHAPE, Vt.IntArray([int(s) for s in array.shape]))
        attr.SetCustomDataByKey(L.KEY_DTYPE, array.dtype.str)


def build_stage(asset: SplatAsset, path: Path, file_format: str, options: UsdWriteOptions | None = None) -> Usd.Stage:
    """The in-memory stage for ``asset`` (see :class:`~animus3d_io.formats.usd_options.UsdWriteOptions`)."""
    opts = options or UsdWriteOptions()
    half, up_axis, root_name = opts.half, opts.up_axis, opts.root_name
    source_frame = asset.metadata.frame.code
    asset = prepare_asset(asset, up_axis)
    canonical: Splats = asset.splats
    baked = asset.baked_motion()
    tcps = L.TIME_CODES_PER_SECOND
    codes = None if baked is None else baked.times * tcps

    layer = Sdf.Layer.CreateAnonymous("." + file_format)
    st = Usd.Stage.Open(layer)
    # Both always authored, also at their fallback values: Blender imports a stage without metersPerUnit at 0.01.
    UsdGeom.SetStageUpAxis(st, UsdGeom.Tokens.y if asset.metadata.frame.code == "RUB" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(st, float(asset.metadata.meters_per_unit))
    st.SetTimeCodesPerSecond(tcps)
    st.SetFramesPerSecond(tcps)
    if codes is not None:
        start, end = stage_range(codes)
        st.SetStartTimeCode(start)
        st.SetEndTimeCode(end)
    layer.customLayerData = {L.NAMESPACE: {"writer": _writer_name(), "version": L.ENCODING_VERSION}}

    root_path = "/" + L.identifier(root_name or asset.metadata.name or L.ROOT_NAME_DEFAULT)
    root = UsdGeom.Xform.Define(st, root_path).GetPrim()
    Usd.ModelAPI(root).SetKind("component")
    st.SetDefaultPrim(root)

    gs = UsdVol.ParticleField3DGaussianSplat.Define(st, f"{root_path}/{L.SPLAT_PRIM}")
    prim = gs.GetPrim()
    w = _SplatPrimWriter(gs, half, path)
    n = canonical.count
    w.set(L.POSITIONS, canonical.means)
    w.set(L.ORIENTATIONS, canonical.quats)
    w.set(L.SCALES, canonical.scales)
    w.set(L.OPACITIES, canonical.opacities)
    w.set(L.SH_COEFFS, canonical.sh.reshape(n * canonical.sh.shape[1], 3))
    w.sh_primvar(canonical.sh_degree)
    gs.CreateRadianceSphericalHarmonicsDegreeAttr().Set(int(canonical.sh_degree))
    gs.CreateProjectionModeHintAttr().Set(opts.projection_hint)
    gs.CreateSortingModeHintAttr().Set(opts.sorting_hint)

    stored_q, stored_s = w.stored(canonical.quats), w.stored(canonical.scales)
    half_ext = ellipsoid_half_extents(stored_q, stored_s)
    extent_attr = gs.CreateExtentAttr()
    extent_attr.Set(_extent_value(w.stored(canonical.means), half_ext))

    view = field_view(asset.motion)
    if baked is not None and codes is not None:  # codes are baked's times, in time codes
        for k, code in enumerate(codes):
            tc = Usd.TimeCode(float(code))
            frame = baked.frame_splats(k, canonical)
            w.set(L.POSITIONS, frame.means, tc)
            if baked.quats is not None:
                w.set(L.ORIENTATIONS, frame.quats, tc)
            if baked.scales is not None:
                w.set(L.SCALES, frame.scales, tc)
            if baked.opacities is not None:
                w.set(L.OPACITIES, frame.opacities, tc)
            if baked.quats is not None or baked.scales is not None:
                frame_half = ellipsoid_half_extents(w.stored(frame.quats), w.stored(frame.scales))
            else:
                frame_half = half_ext
            extent_attr.Set(_extent_value(w.stored(frame.means), frame_half), tc)
        times_attr = prim.CreateAttribute(L.TIMES_ATTR, Sdf.ValueTypeNames.DoubleArray, True, Sdf.VariabilityUniform)
        times_attr.Set(to_vt("double[]", baked.times))

    kind = "none" if asset.motion is None else ("field" if view is not None else "baked")
    info = {
        "version": L.ENCODING_VERSION,
        "writer": _writer_name(),
        "metadata": json.dumps(asset.metadata.to_json()),
        "frame": asset.metadata.frame.code,
        "sourceFrame": source_frame,
        "motion": kind,
        "changing": Vt.StringArray([] if baked is None else list(baked.changing)),
        "precision": "half" if half else "float",
    }
    prim.SetCustomDataByKey(L.NAMESPACE, info)
    _write_extras(prim, canonical.extras)
    if view is not None:
        write_field(prim, view)
    if opts.fallback:
        points = write_fallback(
            st,
            f"{root_path}/{L.FALLBACK_PRIM}",
            canonical,
            baked,
            np.zeros(0) if codes is None else codes,
            asset.metadata.color_space,
            opts.fallback_purpose,
        )
        if opts.fallback_purpose == "default":
            link_fallback(st, prim, points)
    return st


def stage_range(codes: np.ndarray) -> tuple[float, float]:
    """``(startTimeCode, endTimeCode)``: the first and last codes, widened to whole codes when
    they are not (Blender truncates the range to integer frames, which would cut the last frame)."""
    first, last = float(codes[0]), float(codes[-1])
    start = first if abs(first - round(first)) < WHOLE_CODE_TOL else float(math.floor(first))
    end = last if abs(last - round(last)) < WHOLE_CODE_TOL else float(math.ceil(last))
    return start, end


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write ``asset`` to ``path`` (``.usda``, ``.usdc``, ``.usd`` = usdc, or ``.usdz``).

    Args:
        asset: the asset; a motion field is stored as a field *and* as baked time samples.
        path: the final path; the data goes to ``stage.reserve(path)`` and is renamed on commit.
        stage: the atomic-save stage.
        **options: see :class:`~animus3d_io.formats.usd_options.UsdWriteOptions` (``half``, ``fallback``,
            ``up_axis``, ``projection_hint``, ``sorting_hint``, ``fallback_purpose``, ``root_name``);
            strings such as ``"false"`` are parsed, never taken as truthy.

    Raises:
        MissingDependencyError: usd-core is older than 26.3, which has no splat schema (names both versions).
        OptionError: an unknown option or a value of the wrong type (names the option and the valid ones).
        FormatError: a value cannot be stored (e.g. beyond half range).
        SaveError: USD could not write the file (e.g. the disk is full); nothing is replaced.
    """
    L.check_usd_version()
    opts = UsdWriteOptions.parse(options, path=path)
    suffix = path.suffix.lower()
    file_format = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc", ".usdz": "usdc"}.get(suffix)
    if file_format is None:
        raise FormatError(f"USD writer: unsupported suffix {suffix!r} (use .usda, .usdc, .usd or .usdz)", path=path)
    st = build_stage(asset, path, file_format, opts)
    tmp = stage.reserve(path)
    # USD writes its own temporary file beside each file it writes (``<stem>.XXXXXX``): every USD
    # write goes into a scratch folder of this save, which the next save recognises and removes if
    # this one is killed, and the finished file is renamed onto the reserved path.
    scratch = stage.scratch(path)
    if suffix != ".usdz":
        layer_file = scratch / f"layer.{file_format}"
        _export(st, layer_file, path)
        os.replace(layer_file, tmp)
        return
    inner = scratch / (L.identifier(path.stem, fallback="asset") + ".usdc")
    _export(st, inner, path)
    package = scratch / "package.usdz"
    write_usdz(inner, package, target=path)
    os.replace(package, tmp)


def _export(st: Usd.Stage, out: Path, target: Path) -> None:
    """Export the stage's root layer to ``out``; USD's failures become a :class:`SaveError` naming ``target``."""
    try:
        ok = st.GetRootLayer().Export(str(out))
    except Tf.ErrorException as exc:
        message = tf_message(exc)
        code = full_disk_code(out) or (errno.ENOSPC if "No space left on device" in message else None)
        raise SaveError(target, f"USD could not write the layer: {message}", code=code) from exc
    if not ok:
        raise SaveError(target, "USD could not write the layer", code=full_disk_code(out))
