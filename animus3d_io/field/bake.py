"""Baking a motion field into frames: pure functions from field (or asset) to BakedMotion."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..asset import SplatAsset
from ..motion import BakedMotion, frame_times
from ..progress import progress
from ..splats import Splats
from .evaluate import DEFAULT_CHUNK, evaluate_many, normalize_quats_eps
from .model import FieldMotion, MotionField


def bake_field(field: MotionField, canonical: Splats, times: np.ndarray, chunk: int = DEFAULT_CHUNK) -> BakedMotion:
    """Frames of ``canonical`` moved by ``field`` at ``times``.

    Args:
        field: the motion field.
        canonical: the N canonical splats.
        times: ``[T]`` strictly increasing seconds.
        chunk: splats evaluated at once.

    Returns:
        A :class:`BakedMotion` with ``offsets = Δx``, and absolute per-frame
        ``quats = normalize(q + Δq)``, ``scales = σ·exp(Δs)``, ``opacities = sigmoid(logit α + Δo)``
        for the heads the field has (None for the others).
    """
    from ..activations import logit, sigmoid

    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if times.size == 0:
        raise ValueError("bake: times is empty; a motion needs at least one frame")
    if times.size > 1 and not (np.diff(times) > 0).all():
        raise ValueError(f"bake: times {times.tolist()[:8]}: must be strictly increasing")
    cfg = field.config
    n, t_count = canonical.count, times.size
    offsets = np.empty((t_count, n, 3), np.float32)
    quats = np.empty((t_count, n, 4), np.float32) if cfg.has_head("drot") else None
    scales = np.empty((t_count, n, 3), np.float32) if cfg.has_head("dscale") else None
    opacities = np.empty((t_count, n), np.float32) if cfg.has_head("dopacity") else None
    logit_alpha = logit(canonical.opacities) if opacities is not None else None
    block = int(chunk)
    for start in progress(range(0, n, block), desc="baking motion field", total=-(-n // block)):
        stop = min(n, start + block)
        off = evaluate_many(field, canonical.means[start:stop], times, chunk=chunk)
        offsets[:, start:stop] = off.dmeans
        for k in range(t_count):
            if quats is not None:
                quats[k, start:stop] = normalize_quats_eps(canonical.quats[start:stop] + off.dquats[k])
            if scales is not None:
                scales[k, start:stop] = canonical.scales[start:stop] * np.exp(off.dscales[k].astype(np.float64))
            if opacities is not None:
                opacities[k, start:stop] = sigmoid(logit_alpha[start:stop].astype(np.float64) + off.dopacities[k])
    return BakedMotion(times=times, offsets=offsets, quats=quats, scales=scales, opacities=opacities)


def _field_motion(asset: SplatAsset) -> FieldMotion:
    """The asset's field motion, also when a frame change wrapped it (``TransformedMotion``)."""
    motion = asset.motion
    inner = getattr(motion, "inner", None)
    if not isinstance(motion, FieldMotion) and isinstance(inner, FieldMotion):
        motion = inner
    if not isinstance(motion, FieldMotion):
        kind = "none (static asset)" if asset.motion is None else repr(getattr(asset.motion, "kind", "?"))
        raise ValueError(f"asset {asset.metadata.name!r} has no motion field to bake (its motion is {kind})")
    return motion


def _bake_in_field_frame(asset: SplatAsset, times: np.ndarray) -> tuple[BakedMotion, BakedMotion]:
    """``(frames in the field's own frame, the same frames in the asset's frame)``.

    They differ only when a frame change wrapped the field: the field is evaluated on the canonical
    splats mapped back into its frame, and the frames are mapped forward, never altering the field.
    """
    field = _field_motion(asset).field
    if isinstance(asset.motion, FieldMotion):
        baked = bake_field(field, asset.splats, times)
        return baked, baked
    from ..transforms import transform_baked

    inner = bake_field(field, asset.motion.inner_canonical(asset.splats), times)  # exactly the field's splats
    return inner, transform_baked(inner, asset.motion.sim)


def bake_times(asset: SplatAsset, times: np.ndarray | None = None, fps: float | None = None,
               frames: int | None = None) -> np.ndarray:
    """The ``[T]`` seconds :func:`bake` uses (at most one of ``times``, ``fps``, ``frames``).

    ``fps``: every 1/fps s over the field's time range (end kept when it falls on a frame);
    ``frames``: that many evenly spaced frames, ends included (e.g. 2T − 1 for refinement);
    none: the asset's ``metadata.fps`` if set, else the config's ``frames`` evenly spaced.
    """
    field = _field_motion(asset).field
    given = [name for name, v in (("times", times), ("fps", fps), ("frames", frames)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"bake: give at most one of times, fps, frames (got {', '.join(given)})")
    if times is not None:
        return np.asarray(times, dtype=np.float64).reshape(-1)
    if fps is not None:
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"bake: fps {fps!r}: must be a positive number")
        return frame_times(field.time_range, float(fps))
    if frames is not None:
        if int(frames) != frames or int(frames) < 2:
            raise ValueError(f"bake: frames {frames!r}: must be an integer ≥ 2")
        return field.config.frame_times(int(frames))
    if asset.metadata.fps:
        return frame_times(field.time_range, float(asset.metadata.fps))
    return field.config.frame_times()


def bake(asset: SplatAsset, times: np.ndarray | None = None, fps: float | None = None,
         frames: int | None = None) -> BakedMotion:
    """Bake an asset's motion field (see :func:`bake_times` for which times).

    Raises:
        ValueError: the asset's motion is not a :class:`FieldMotion`, or the times are invalid.
    """
    return _bake_in_field_frame(asset, bake_times(asset, times, fps, frames))[1]


def rebake(asset: SplatAsset, fps: float | None = None, frames: int | None = None) -> SplatAsset:
    """A copy of ``asset`` whose field cache holds freshly baked frames (the field unchanged).

    The metadata's ``fps`` becomes the bake's frame rate (``(frames − 1) / duration`` for
    ``frames``) and its ``time_range`` the field's.
    """
    motion = _field_motion(asset)
    times = bake_times(asset, fps=fps, frames=frames)
    inner_baked = _bake_in_field_frame(asset, times)[0]
    t0, t1 = motion.field.time_range
    if fps is not None:
        rate = float(fps)
    elif frames is None and asset.metadata.fps:
        rate = float(asset.metadata.fps)
    else:
        rate = (times.size - 1) / (t1 - t0)
    metadata = asset.metadata.replace(fps=rate, time_range=(t0, t1))
    new_motion = motion.with_baked(inner_baked)
    if not isinstance(asset.motion, FieldMotion):  # keep the frame change's wrapper around the field
        new_motion = dataclasses.replace(asset.motion, inner=new_motion)
    return asset.replace(motion=new_motion, metadata=metadata)
