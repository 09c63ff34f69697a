"""The time-varying splat asset: canonical splats, an optional motion, and metadata."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .metadata import COLOR_SPACES, Metadata
from .motion import BakedMotion, Motion, frame_times
from .splats import Splats
from .validate import ensure_valid

__all__ = ["COLOR_SPACES", "Metadata", "SplatAsset"]


@dataclass(frozen=True, eq=False, repr=False)
class SplatAsset:
    """Canonical splats plus an optional motion, plus metadata.

    Attributes:
        splats: the canonical (rest) splats, N of them.
        motion: None (static), a :class:`~animus3d_io.motion.BakedMotion`, or any other
            :class:`~animus3d_io.motion.Motion` (e.g. a neural motion field); formats that cannot
            carry that kind write :meth:`baked_motion` instead.
        metadata: see :class:`Metadata`.
    """

    splats: Splats
    motion: Motion | None = None
    metadata: Metadata = field(default_factory=Metadata)

    @property
    def is_animated(self) -> bool:
        """True when the asset has a motion."""
        return self.motion is not None

    @property
    def count(self) -> int:
        """N."""
        return self.splats.count

    def replace(self, **changes: Any) -> SplatAsset:
        """A copy with some fields replaced."""
        return replace(self, **changes)

    def baked_motion(self, times: np.ndarray | None = None) -> BakedMotion | None:
        """The motion as baked frames (None for a static asset).

        Args:
            times: ``[T]`` seconds to bake at; None keeps baked frames as they are, and bakes a
                non-baked motion at ``metadata.fps`` over its time range.
        """
        if self.motion is None:
            return None
        if isinstance(self.motion, BakedMotion) or times is not None:
            return self.motion.to_baked(self.splats, times)
        if self.metadata.fps and self.metadata.time_range:
            return self.motion.to_baked(self.splats, frame_times(self.metadata.time_range, self.metadata.fps))
        return self.motion.to_baked(self.splats, None)

    @property
    def time_range(self) -> tuple[float, float] | None:
        """The metadata's time range, else the motion's, else None (static)."""
        if self.metadata.time_range is not None:
            return self.metadata.time_range
        if self.motion is not None:
            return self.motion.time_range
        return None

    def splats_at(self, t: float) -> Splats:
        """The splats at time ``t`` seconds (the canonical splats when static): the motion's own
        :meth:`~animus3d_io.motion.Motion.sample`, so a field is evaluated, not interpolated."""
        if self.motion is None:
            return self.splats
        return self.motion.sample(t, self.splats)

    def ensure_valid(self) -> None:
        """Raise :class:`~animus3d_io.errors.ValidationError` listing every problem found
        (:func:`animus3d_io.validate` returns them instead)."""
        ensure_valid(self)

    def validate(self) -> None:
        """Deprecated name of :meth:`ensure_valid` ("validate" returns problems everywhere else)."""
        warnings.warn("SplatAsset.validate() is deprecated; use ensure_valid()", DeprecationWarning, 2)
        ensure_valid(self)

    def __repr__(self) -> str:
        """One line: name, N, SH degree, motion kind and frames, fps, coordinate frame."""
        md = self.metadata
        parts = [repr(md.name)] if md.name else []
        parts += [f"N={self.count:,}", f"SH degree {self.splats.sh_degree}"]
        if self.motion is None:
            parts.append("static")
        else:
            parts.append(f"motion {self.motion!r}")
        if md.fps is not None:
            parts.append(f"{md.fps:g} fps")
        parts.append(f"frame {md.frame.code}")
        return f"SplatAsset({', '.join(parts)})"
