"""From a trained torch motion field to files: map the field back from the unit box to the asset's
coordinates, bake T frames, attach both to an :class:`animus3d_io.SplatAsset` (:func:`build_asset`),
and save it in every requested format with the run's config beside each file (:func:`save_outputs`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import animus3d_io
from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.field import FieldDrivenMotion, MotionField, bake_field
from animus3d_io.splats import Splats

from .config import RunConfig
from .unit_box import NormalizeTransform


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
        A :class:`SplatAsset` with a :class:`~animus3d_io.field.FieldDrivenMotion` whose cache holds
        ``field.config.frames`` baked frames.
    """
    mapped = field_to_asset_frame(field, transform)
    times = mapped.config.frame_times()
    baked = bake_field(mapped, canonical, times)
    info = dict(metadata.provenance)
    info.update(provenance or {})
    meta = metadata.replace(fps=float(fps), time_range=(float(times[0]), float(times[-1])), provenance=info)
    return SplatAsset(splats=canonical, motion=FieldDrivenMotion(mapped, baked), metadata=meta)


def save_outputs(asset: SplatAsset, paths: list[Path], config: RunConfig) -> tuple[list[Path], dict[str, str]]:
    """Save ``asset`` to every path through :func:`animus3d_io.save`, writing ``<path>.config.json`` beside each.

    Returns:
        ``(written paths, {path: error message})``: a format that fails (or whose module is not
        there yet) is reported, not raised, so the other formats are still written.
    """
    written: list[Path] = []
    failures: dict[str, str] = {}
    for p in paths:
        p = Path(p)
        try:
            written.extend(animus3d_io.save(asset, p))
        except Exception as exc:  # noqa: BLE001 - report every format's failure, keep writing the others
            failures[str(p)] = f"{type(exc).__name__}: {exc}"
            continue
        config.save(p.with_name(p.name + ".config.json"))
    return written, failures
