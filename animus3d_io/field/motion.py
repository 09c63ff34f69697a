"""The motion field as an asset's motion: :class:`FieldDrivenMotion` (a field plus its baked-frame cache),
:func:`field_view` (the one way to find the field inside any motion, also through a frame change),
and baking an asset's field (:func:`bake`, :func:`rebake`, :func:`times_for_bake`).

Layers: :mod:`.model` holds the field's data, :mod:`.evaluate` evaluates it, :mod:`.bake` bakes it
into frames (pure functions); this module puts it in an asset.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from ..errors import Problem
from ..motion import BakedMotion, Motion, frame_times
from ..splats import Splats
from ..transforms.frames import Similarity, TransformedMotion, transform_baked
from ..validate import motion_problems
from .bake import bake_field
from .evaluate import apply_offsets, evaluate
from .model import MotionField

if TYPE_CHECKING:
    from ..asset import SplatAsset


class FieldDrivenMotion:
    """An asset motion given by a :class:`MotionField`, with an optional cache of baked frames.

    The field is authoritative: :attr:`baked` only caches frames baked from it (writers may also
    write them as plain frames for readers that do not know the field). ``asset.motion`` may hold
    a FieldDrivenMotion wherever it may hold a :class:`~animus3d_io.motion.BakedMotion`.

    Args:
        field: the motion field.
        baked: frames baked from ``field``, or None.
    """

    kind: ClassVar[str] = "field"
    authoritative: ClassVar[str] = "field"

    def __init__(self, field: MotionField, baked: BakedMotion | None = None):
        if not isinstance(field, MotionField):
            raise TypeError(f"field must be a MotionField, not {type(field).__name__}")
        if baked is not None and not isinstance(baked, BakedMotion):
            raise TypeError(f"baked must be a BakedMotion or None, not {type(baked).__name__}")
        self.field = field
        self.baked = baked

    @property
    def time_range(self) -> tuple[float, float]:
        """The field's ``(t0, t1)`` seconds."""
        return self.field.time_range

    @property
    def nbytes(self) -> int:
        """Bytes held by the field and the baked cache."""
        return self.field.nbytes + (0 if self.baked is None else self.baked.nbytes)

    @property
    def changing(self) -> tuple[str, ...]:
        """Names of the per-splat attributes this motion animates."""
        names = {"dpos": "means", "drot": "quats", "dscale": "scales", "dopacity": "opacities"}
        return tuple(names[h] for h in self.field.config.head_names)

    def with_baked(self, baked: BakedMotion | None) -> FieldDrivenMotion:
        """A copy whose cache is ``baked``."""
        return FieldDrivenMotion(self.field, baked)

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        """Baked frames of ``canonical``.

        Args:
            canonical: the asset's canonical splats.
            times: ``[T]`` seconds to evaluate the field at; None returns the cached frames, or
                (no cache) bakes ``config.frames`` evenly spaced frames over the time range.
                Times equal to the cache's return the cache.
        """
        if times is None:
            if self.baked is not None:
                return self.baked
            times = self.field.config.frame_times()
        times = np.asarray(times, dtype=np.float64)
        if (
            self.baked is not None
            and np.array_equal(times, self.baked.times)
            and self.baked.offsets.shape[1] == canonical.count
        ):
            return self.baked
        return bake_field(self.field, canonical, times)

    def sample(self, t: float, canonical: Splats) -> Splats:
        """The splats at time ``t`` seconds, evaluated from the field (not interpolated)."""
        return apply_offsets(canonical, evaluate(self.field, canonical.means, float(t)))

    def validate(self, n: int) -> list[Problem]:
        """Located problems for an asset of ``n`` canonical splats (the baked cache included)."""
        out = self.field.problems()
        if self.baked is not None:
            for p in motion_problems(self.baked, n):
                out.append(
                    Problem(
                        p.attribute.replace("motion.", "motion.baked.", 1),
                        p.index,
                        p.value,
                        p.message,
                        p.count,
                        p.severity,
                    )
                )
        return out

    def cache_problems(self, canonical: Splats, atol: float = 1e-4) -> list[Problem]:
        """Whether the baked cache agrees with the field: one Problem per frame that differs.

        Args:
            canonical: the asset's canonical splats.
            atol: largest absolute difference allowed in any offset or attribute (a quaternion is
                compared with the field's up to its sign).
        """
        if self.baked is None:
            return []
        fresh = bake_field(self.field, canonical, self.baked.times)
        out = []
        for name in ("offsets", "quats", "scales", "opacities"):
            a, b = getattr(self.baked, name), getattr(fresh, name)
            if (a is None) != (b is None):
                out.append(
                    Problem(
                        f"motion.baked.{name}",
                        None,
                        None,
                        "present in one of the cache and the field but not the other",
                    )
                )
                continue
            if a is None:
                continue
            diff = np.abs(a.astype(np.float64) - b)
            if name == "quats":  # q and −q are the same orientation (a glTF writer aligns hemispheres)
                diff = np.minimum(diff.max(axis=-1), np.abs(a.astype(np.float64) + b).max(axis=-1))
            diff = diff.reshape(a.shape[0], -1).max(axis=1)
            bad = np.flatnonzero(diff > atol)
            if bad.size:
                out.append(
                    Problem(
                        f"motion.baked.{name}",
                        int(bad[0]),
                        float(diff[bad[0]]),
                        f"cached frame differs from the field by more than {atol}",
                        count=int(bad.size),
                    )
                )
        return out

    def __repr__(self) -> str:
        cache = "no cache" if self.baked is None else f"{self.baked.num_frames} baked frames"
        return f"FieldDrivenMotion({self.field!r}, {cache})"


@dataclass(frozen=True)
class FieldView:
    """Where the motion field of an asset's motion sits.

    Attributes:
        motion: the :class:`FieldDrivenMotion` (the field and its cache, in the field's own frame).
        sim: the similarity from the field's frame to the asset's, or None when they are the same.
        outer: the motion as the asset holds it (``motion`` itself, or the frame change around it).
    """

    motion: FieldDrivenMotion
    sim: Similarity | None
    outer: Motion

    @property
    def field(self) -> MotionField:
        """The motion field."""
        return self.motion.field

    def matrix(self) -> np.ndarray:
        """``[4, 4]`` map from the field's frame to the asset's (identity when they are the same)."""
        return np.eye(4) if self.sim is None else np.asarray(self.sim.matrix(), np.float64)

    def field_canonical(self, canonical: Splats) -> Splats:
        """The asset's N canonical splats as the field sees them (exactly the ones it was made for)."""
        if isinstance(self.outer, TransformedMotion):
            return self.outer.inner_canonical(canonical)
        return canonical

    def to_asset_frame(self, baked: BakedMotion) -> BakedMotion:
        """Frames baked in the field's frame, mapped into the asset's."""
        return baked if self.sim is None else transform_baked(baked, self.sim)

    def cache_problems(self, canonical: Splats, atol: float = 1e-4) -> list[Problem]:
        """Whether the field's baked cache agrees with the field (:meth:`FieldDrivenMotion.cache_problems`),
        checked on the canonical splats the field sees."""
        return self.motion.cache_problems(self.field_canonical(canonical), atol)

    def rewrap(self, motion: FieldDrivenMotion) -> Motion:
        """``motion`` (a field motion in the same frame as this one) placed where this one sits."""
        if isinstance(self.outer, TransformedMotion):
            return dataclasses.replace(self.outer, inner=motion)
        return motion


def field_view(motion: Motion | None) -> FieldView | None:
    """The motion field inside ``motion`` (itself a :class:`FieldDrivenMotion`, or one behind a frame
    change), or None when it holds none (static, baked frames)."""
    if isinstance(motion, FieldDrivenMotion):
        return FieldView(motion, None, motion)
    if isinstance(motion, TransformedMotion) and isinstance(motion.inner, FieldDrivenMotion):
        return FieldView(motion.inner, motion.sim, motion)
    return None


def _require_view(asset: SplatAsset) -> FieldView:
    view = field_view(asset.motion)
    if view is None:
        kind = "none (static asset)" if asset.motion is None else repr(asset.motion.kind)
        raise ValueError(f"asset {asset.metadata.name!r} has no motion field to bake (its motion is {kind})")
    return view


def times_for_bake(
    asset: SplatAsset, times: np.ndarray | None = None, fps: float | None = None, frames: int | None = None
) -> np.ndarray:
    """The ``[T]`` seconds :func:`bake` uses (at most one of ``times``, ``fps``, ``frames``).

    ``fps``: every 1/fps s from the start of the field's time range, up to and including its end
    when the end falls on a frame (within 1e-9 s), else the last frame before the end
    (:func:`animus3d_io.motion.frame_times`); ``frames``: that many evenly spaced frames, both ends
    included (e.g. 2T − 1 for refinement); none: the asset's ``metadata.fps`` if set, else the
    config's ``frames`` evenly spaced.
    """
    field = _require_view(asset).field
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


def bake(
    asset: SplatAsset, times: np.ndarray | None = None, fps: float | None = None, frames: int | None = None
) -> BakedMotion:
    """Bake an asset's motion field, in the asset's frame (see :func:`times_for_bake` for which times).

    Raises:
        ValueError: the asset's motion holds no field, or the times are invalid.
    """
    view = _require_view(asset)
    inner = bake_field(view.field, view.field_canonical(asset.splats), times_for_bake(asset, times, fps, frames))
    return view.to_asset_frame(inner)


def rebake(asset: SplatAsset, fps: float | None = None, frames: int | None = None) -> SplatAsset:
    """A copy of ``asset`` whose field cache holds freshly baked frames (the field unchanged).

    The metadata's ``fps`` becomes the bake's frame rate (``(frames − 1) / duration`` for
    ``frames``) and its ``time_range`` the field's. A frame change around the field is kept.
    """
    view = _require_view(asset)
    times = times_for_bake(asset, fps=fps, frames=frames)
    inner_baked = bake_field(view.field, view.field_canonical(asset.splats), times)
    t0, t1 = view.field.time_range
    if fps is not None:
        rate = float(fps)
    elif frames is None and asset.metadata.fps:
        rate = float(asset.metadata.fps)
    else:
        rate = (times.size - 1) / (t1 - t0)
    metadata = asset.metadata.replace(fps=rate, time_range=(t0, t1))
    return asset.replace(motion=view.rewrap(view.motion.with_baked(inner_baked)), metadata=metadata)


def bake_times(
    asset: SplatAsset, times: np.ndarray | None = None, fps: float | None = None, frames: int | None = None
) -> np.ndarray:
    """Deprecated name of :func:`times_for_bake` (it bakes nothing)."""
    warnings.warn("animus3d_io.field.bake_times is deprecated; use times_for_bake", DeprecationWarning, 2)
    return times_for_bake(asset, times, fps, frames)


def __getattr__(name: str) -> object:
    if name == "FieldMotion":  # deprecated: "FieldMotion" and "MotionField" named different things
        warnings.warn("FieldMotion is deprecated; use FieldDrivenMotion", DeprecationWarning, 2)
        return FieldDrivenMotion
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
