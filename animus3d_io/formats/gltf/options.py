"""Writer and reader options of the glTF format, parsed from keyword arguments or CLI strings."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from ...errors import FormatError
from .names import ANIMATION_MODES

ROTATION_ENCODINGS = ("float", "short", "byte")
UNIT_ENCODINGS = ("float", "ushort", "ubyte")
BUFFER_MODES = ("external", "embedded")


@dataclass(frozen=True)
class GltfWriteOptions:
    """How :func:`animus3d_io.formats.gltf.write` lays an asset out.

    Attributes:
        animation: ``"morph"`` (one morph target per frame, weights animation; default) or
            ``"flipbook"`` (one node per frame switched by STEP scale keys).
        rotation: ``"float"``, or normalized ``"short"`` / ``"byte"`` quaternion components.
        scale: ``"float"``, or normalized ``"ushort"`` / ``"ubyte"`` (every σ must be ≤ 1).
        opacity: ``"float"``, or normalized ``"ushort"`` / ``"ubyte"``.
        sh_degree: keep SH bands up to this degree (0..3); None keeps them all.
        buffer: for ``.gltf``: ``"external"`` (a ``.bin`` beside it) or ``"embedded"`` (data URI).
        color_fallback: write ``COLOR_0`` (linear RGB, alpha = opacity) for plain viewers.
    """

    animation: str = "morph"
    rotation: str = "float"
    scale: str = "float"
    opacity: str = "float"
    sh_degree: int | None = None
    buffer: str = "external"
    color_fallback: bool = True

    def __post_init__(self) -> None:
        choices = {
            "animation": ANIMATION_MODES,
            "rotation": ROTATION_ENCODINGS,
            "scale": UNIT_ENCODINGS,
            "opacity": UNIT_ENCODINGS,
            "buffer": BUFFER_MODES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise FormatError(f"glTF option {name}: must be one of {list(allowed)}", value=getattr(self, name))
        if self.sh_degree is not None and self.sh_degree not in (0, 1, 2, 3):
            raise FormatError("glTF option sh_degree: must be 0, 1, 2 or 3", value=self.sh_degree)

    @staticmethod
    def from_options(options: dict[str, Any]) -> GltfWriteOptions:
        """Build from ``save(..., **options)``; values may be strings (``--option key=value``)."""
        known = {f.name for f in fields(GltfWriteOptions)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise FormatError(f"unknown glTF writer option(s) {unknown}; known: {sorted(known)}")
        parsed: dict[str, Any] = {}
        for key, value in options.items():
            if key == "sh_degree" and isinstance(value, str):
                value = None if value.lower() in ("none", "") else _int(key, value)
            elif key == "color_fallback" and isinstance(value, str):
                value = _bool(key, value)
            parsed[key] = value
        return GltfWriteOptions(**parsed)


def _int(key: str, value: str) -> int:
    try:
        return int(value)
    except ValueError as exc:
        raise FormatError(f"glTF option {key}: expected an integer", value=value) from exc


def _bool(key: str, value: str) -> bool:
    low = value.lower()
    if low in ("1", "true", "yes", "on"):
        return True
    if low in ("0", "false", "no", "off"):
        return False
    raise FormatError(f"glTF option {key}: expected true or false", value=value)
