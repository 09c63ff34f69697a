"""What an asset says about itself: name, frame rate, time range, coordinate frame, units,
colour space and provenance (:class:`Metadata`)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from .frame import CoordinateFrame, as_frame

COLOR_SPACES = ("srgb_rec709_display", "lin_rec709_display")
"""The colour spaces an asset may declare (``Metadata.color_space``)."""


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
