"""From a trained torch motion field to an :class:`animus3d_io.SplatAsset`: map the field back
from the unit box to the asset's coordinates, bake T frames, attach both."""

from __future__ import annotations

from typing import Any

import numpy as np

from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.field import FieldMotion, MotionField, bake_field
from animus3d_io.splats import Splats

from .cameras import NormalizeTransform


def field_to_asset_frame(field: MotionField, transform: NormalizeTransform) -> MotionField:
    """The same motion expressed in the asset's coordinates instead of the unit box.

    The unit box is ``p_unit = (p − c)·s`` (no rotation). The field reads positions through its
    bounds, so moving the bounds with the points (``lo' = lo/s + c``) keeps every grid lookup
    identical; its position head outputs unit-box displacements, so the last ``dpos`` layer
    (weight and bias) is divided by ``s``. Rotation, log-scale and logit-opacity heads are
    invariant under a uniform scale and translation and stay as they are.
    """
    cfg = field.config
    lo = transform.inverse_means(np.asarray(cfg.bounds_min, np.float64))
    hi = transform.inverse_means(np.asarray(cfg.bounds_max, np.float64))
    new_cfg = cfg.replace(bounds_min=tuple(lo.tolist()), bounds_max=tuple(hi.tolist()))
    arrays = {k: np.array(v, dtype=np.float32, copy=True) for k, v in field.arrays.items()}
    last = cfg.mlp.head_depth - 1
    for part in ("weight", "bias"):
        name = f"head.dpos.{last}.{part}"
        arrays[name] = (arrays[name].astype(np.float64) / transform.scale).astype(np.float32)
    return MotionField(new_cfg, arrays)


def build_asset(
    canonical: Splats,
    field: MotionField,
    transform: NormalizeTransform,
    metadata: Metadata,
    fps: float,
    provenance: dict[str, Any] | None = None,
) -> SplatAsset:
    """The animated asset: canonical splats (asset coordinates), the field, and its baked frames.

    Args:
        canonical: the canonical splats in the asset's own coordinates (not normalised).
        field: the trained field in unit-box coordinates.
        transform: the normalisation used in training.
        metadata: the input asset's metadata (frame, units, colour space are kept).
        fps: frames per second; the field's ``config.frames`` frames are baked over its range.
        provenance: extra JSON merged into ``metadata.provenance``.

    Returns:
        A :class:`SplatAsset` with a :class:`~animus3d_io.field.FieldMotion` whose cache holds
        ``field.config.frames`` baked frames.
    """
    mapped = field_to_asset_frame(field, transform)
    times = mapped.config.frame_times()
    baked = bake_field(mapped, canonical, times)
    info = dict(metadata.provenance)
    info.update(provenance or {})
    meta = metadata.replace(fps=float(fps), time_range=(float(times[0]), float(times[-1])), provenance=info)
    return SplatAsset(splats=canonical, motion=FieldMotion(mapped, baked), metadata=meta)
