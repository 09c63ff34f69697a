"""The DCC fallback: a ``UsdGeomPoints`` prim with the splats' time-sampled centres.

USD builds that know ``ParticleField3DGaussianSplat`` (Blender 5.3, OpenUSD ≥ 25.11) draw the
splats; older ones (Blender 4.5 drops the prim silently) need points. The ``FallbackPoints`` prim
carries

- ``points``: the same positions (default = canonical, one time sample per frame);
- ``widths`` (vertex): 2·σ̄ with σ̄ the geometric mean of the three σ (time-sampled when σ animates);
- ``primvars:displayColor`` (vertex): clamp(0.5 + SH_C0·DC), decoded to linear when the asset's
  colour space is sRGB; ``primvars:displayOpacity`` (vertex): α (time-sampled when α animates);
- ``extent``: centres ± width/2, per time sample.

With the default purpose it is hidden (``visibility = invisible``) and :func:`link_fallback` makes
the splat prim reference it and maps the splat type to ``Points`` in the stage's
``fallbackPrimTypes``: a build that knows the schema shows the splats once, and a build that does
not reads the splat prim itself as this animated Points prim. Both Blender versions import it once
(checked with bpy 4.5.15 and 5.3.1, ``tests/test_blender_import.py``); a visible sibling Points
prim is imported by Blender 5.3 as a second object on top of the splats.

Our reader ignores it when a splat prim is present, and reads it as isotropic splats (with a
warning) when it is the only thing in the file.
"""

from __future__ import annotations

import warnings

import numpy as np
from pxr import Usd, UsdGeom, Vt

from ...errors import FormatError
from ...motion import BakedMotion
from ...splats import Splats
from .geometry import dc_from_display_colors, display_colors, extent_f32, widths_from_scales
from .layout import FALLBACK_PRIM_TYPES
from .vtarrays import from_vt, to_vt

DEFAULT_WIDTH = 1.0
"""Width assumed when a Points prim has none (σ = width / 2)."""


def _extent(points: np.ndarray, widths: np.ndarray) -> np.ndarray:
    if points.shape[0] == 0:
        return np.zeros((2, 3), np.float32)
    half = widths.astype(np.float64)[:, None] / 2.0
    p = points.astype(np.float64)
    return extent_f32(np.stack([(p - half).min(axis=0), (p + half).max(axis=0)]))


def write_fallback(
    stage: Usd.Stage,
    path: str,
    canonical: Splats,
    baked: BakedMotion | None,
    codes: np.ndarray,
    color_space: str,
    purpose: str = "default",
) -> Usd.Prim:
    """Author the Points fallback at ``path``.

    Args:
        stage: the stage being written.
        path: prim path of the new Points prim.
        canonical: the splats (their values become the default values).
        baked: the frames, or None for a static asset.
        codes: ``[T]`` time codes of the frames.
        color_space: the asset's colour space (decides the sRGB decode of displayColor).
        purpose: the prim's ``purpose``; with ``default`` none is authored (the writer then hides
            the prim and links it with :func:`link_fallback`).
    """
    pts = UsdGeom.Points.Define(stage, path)
    prim = pts.GetPrim()
    widths = widths_from_scales(canonical.scales)
    pts.CreatePointsAttr().Set(to_vt("point3f[]", canonical.means))
    pts.CreateWidthsAttr().Set(to_vt("float[]", widths))
    pts.SetWidthsInterpolation(UsdGeom.Tokens.vertex)
    color = pts.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex)
    color.Set(to_vt("color3f[]", display_colors(canonical.sh[:, 0, :], color_space)))
    opacity = pts.CreateDisplayOpacityPrimvar(UsdGeom.Tokens.vertex)
    opacity.Set(to_vt("float[]", canonical.opacities))
    pts.CreateExtentAttr().Set(to_vt("float3[]", _extent(canonical.means, widths)))
    if purpose != "default":
        pts.CreatePurposeAttr().Set(purpose)
    if baked is not None:
        points_attr, widths_attr, extent_attr = pts.GetPointsAttr(), pts.GetWidthsAttr(), pts.GetExtentAttr()
        for k, code in enumerate(codes):
            frame = baked.frame_splats(k, canonical)
            tc = Usd.TimeCode(float(code))
            points_attr.Set(to_vt("point3f[]", frame.means), tc)
            w = widths_from_scales(frame.scales) if baked.scales is not None else widths
            if baked.scales is not None:
                widths_attr.Set(to_vt("float[]", w), tc)
            if baked.opacities is not None:
                opacity.Set(to_vt("float[]", frame.opacities), tc)
            extent_attr.Set(to_vt("float3[]", _extent(frame.means, w)), tc)
    return prim


def link_fallback(stage: Usd.Stage, splat_prim: Usd.Prim, points_prim: Usd.Prim) -> None:
    """Hide ``points_prim`` and make it what USD builds without the splat schema see instead of
    ``splat_prim``.

    ``points_prim`` gets ``visibility = invisible``; ``splat_prim`` gets an internal reference to
    it (so it composes ``points``, ``widths`` and the display primvars, its own attributes staying
    stronger) and a local ``visibility = inherited``; the stage's ``fallbackPrimTypes`` maps
    ``ParticleField3DGaussianSplat`` to ``Points``.
    """
    UsdGeom.Imageable(points_prim).CreateVisibilityAttr().Set(UsdGeom.Tokens.invisible)
    splat_prim.GetReferences().AddInternalReference(points_prim.GetPath())
    UsdGeom.Imageable(splat_prim).CreateVisibilityAttr().Set(UsdGeom.Tokens.inherited)
    fallback_types = {name: Vt.TokenArray(types) for name, types in FALLBACK_PRIM_TYPES.items()}
    if not stage.SetMetadata("fallbackPrimTypes", fallback_types):
        raise RuntimeError("USD refused the stage's fallbackPrimTypes")


def _vertex_array(attr: Usd.Attribute, type_name: str, time: Usd.TimeCode) -> np.ndarray | None:
    if not attr or not attr.HasValue():
        return None
    value = attr.Get(time)
    return None if value is None else np.asarray(from_vt(value, type_name), np.float32)


def read_points(prim: Usd.Prim, color_space: str, source: str) -> tuple[Splats, BakedMotion | None, list[float]]:
    """Isotropic splats from a Points prim; warns that orientation, anisotropy and SH are unknown.

    Returns:
        ``(splats, motion, codes)``: canonical splats (default values, else the first sample),
        the baked motion at the prim's time codes (None when nothing is time-sampled) and the codes.
    """
    warnings.warn(
        f"{source}: {prim.GetPath()}: no ParticleField3DGaussianSplat prim; reading the UsdGeomPoints "
        "prim as isotropic splats (σ = width/2, identity rotation, SH degree 0 from displayColor)",
        stacklevel=3,
    )
    pts = UsdGeom.Points(prim)
    attrs = {
        "points": (pts.GetPointsAttr(), "point3f[]"),
        "widths": (pts.GetWidthsAttr(), "float[]"),
        "color": (pts.GetDisplayColorAttr(), "color3f[]"),
        "opacity": (pts.GetDisplayOpacityAttr(), "float[]"),
    }
    codes = sorted({c for attr, _ in attrs.values() if attr for c in attr.GetTimeSamples()})

    def at(time: Usd.TimeCode) -> Splats:
        means = _vertex_array(attrs["points"][0], "point3f[]", time)
        means = np.zeros((0, 3), np.float32) if means is None else means
        n = means.shape[0]
        widths = _vertex_array(attrs["widths"][0], "float[]", time)
        if widths is None or widths.shape[0] != n:
            widths = (
                np.full(n, DEFAULT_WIDTH, np.float32)
                if widths is None or widths.shape[0] != 1
                else np.full(n, widths[0], np.float32)
            )
        color = _vertex_array(attrs["color"][0], "color3f[]", time)
        dc = (
            np.zeros((n, 3), np.float32)
            if color is None or color.shape[0] != n
            else dc_from_display_colors(color, color_space)
        )
        opacity = _vertex_array(attrs["opacity"][0], "float[]", time)
        opacities = np.ones(n, np.float32) if opacity is None or opacity.shape[0] != n else opacity
        quats = np.zeros((n, 4), np.float32)
        quats[:, 0] = 1.0
        sigma = np.repeat((widths.astype(np.float64) / 2.0)[:, None], 3, axis=1)
        return Splats(means=means, quats=quats, scales=sigma, opacities=opacities, sh=dc[:, None, :])

    points_attr = attrs["points"][0]
    has_default = bool(points_attr) and points_attr.Get(Usd.TimeCode.Default()) is not None
    canonical = at(Usd.TimeCode.Default() if has_default or not codes else Usd.TimeCode(codes[0]))
    if not codes:
        return canonical, None, []
    frames = [at(Usd.TimeCode(c)) for c in codes]
    for code, frame in zip(codes, frames):
        if frame.count != canonical.count:
            raise FormatError(
                f"at time code {code}: {frame.count} points, but the prim has {canonical.count}",
                path=source,
                element=str(prim.GetPath()),
                attribute="points",
                value=frame.count,
            )
    animated_scales = bool(attrs["widths"][0]) and attrs["widths"][0].GetNumTimeSamples() > 0
    animated_alpha = bool(attrs["opacity"][0]) and attrs["opacity"][0].GetNumTimeSamples() > 0
    motion = BakedMotion(
        times=np.asarray(codes, np.float64),  # the caller divides by timeCodesPerSecond
        offsets=np.stack([f.means - canonical.means for f in frames]),
        scales=np.stack([f.scales for f in frames]) if animated_scales else None,
        opacities=np.stack([f.opacities for f in frames]) if animated_alpha else None,
    )
    return canonical, motion, [float(c) for c in codes]
