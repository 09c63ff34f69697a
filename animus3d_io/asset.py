"""The time-varying splat asset: canonical splats, an optional motion, and metadata."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .frame import CoordinateFrame, as_frame
from .motion import BakedMotion, Motion, frame_times
from .splats import Splats

COLOR_SPACES = ("srgb_rec709_display", "lin_rec709_display")


@dataclass(frozen=True)
class Metadata:
    """What an asset says about itself.

    Attributes:
        name: a human-readable name.
        fps: frames per second of the motion, or None for a static asset.
        time_range: ``(start, end)`` seconds, or None to take the motion's own range.
        frame: what +x/+y/+z mean (see :mod:`animus3d_io.frame`); PLY files record none, so
            their reader assumes ``RDF`` (COLMAP) unless told otherwise.
        meters_per_unit: metres per scene unit.
        color_space: ``srgb_rec709_display`` (3DGS default) or ``lin_rec709_display``.
        provenance: free-form JSON-serialisable information (tool, source file, prompt …).
    """

    name: str = ""
    fps: float | None = None
    time_range: tuple[float, float] | None = None
    frame: CoordinateFrame = field(default_factory=lambda: CoordinateFrame("RDF"))
    meters_per_unit: float = 1.0
    color_space: str = "srgb_rec709_display"
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "frame", as_frame(self.frame))
        if self.time_range is not None:
            object.__setattr__(self, "time_range", (float(self.time_range[0]), float(self.time_range[1])))

    def replace(self, **changes: Any) -> Metadata:
        """A copy with some fields replaced."""
        return replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict (the frame as its three-letter code)."""
        return {
            "name": self.name,
            "fps": self.fps,
            "time_range": None if self.time_range is None else list(self.time_range),
            "frame": self.frame.code,
            "meters_per_unit": self.meters_per_unit,
            "color_space": self.color_space,
            "provenance": self.provenance,
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> Metadata:
        """Inverse of :meth:`to_json`; unknown keys are ignored, missing ones take defaults."""
        tr = data.get("time_range")
        return Metadata(
            name=str(data.get("name", "")),
            fps=None if data.get("fps") is None else float(data["fps"]),
            time_range=None if tr is None else (float(tr[0]), float(tr[1])),
            frame=CoordinateFrame(data.get("frame", "RDF")),
            meters_per_unit=float(data.get("meters_per_unit", 1.0)),
            color_space=str(data.get("color_space", "srgb_rec709_display")),
            provenance=dict(data.get("provenance", {})),
        )


@dataclass(frozen=True, eq=False)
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
        """The metadata's time range, else the baked motion's, else None."""
        if self.metadata.time_range is not None:
            return self.metadata.time_range
        if self.motion is not None:
            return getattr(self.motion, "time_range", None)
        return None

    def splats_at(self, t: float) -> Splats:
        """The splats at time ``t`` seconds (the canonical splats when static)."""
        if self.motion is None:
            return self.splats
        if not isinstance(self.motion, BakedMotion) and hasattr(self.motion, "sample"):
            return self.motion.sample(t, self.splats)  # a field evaluates exactly
        return self.baked_motion().sample(t, self.splats)

    def validate(self) -> None:
        """Raise :class:`~animus3d_io.errors.ValidationError` listing every problem found."""
        from .validate import ensure_valid

        ensure_valid(self)
