"""Coordinate frames: what +x, +y and +z of an asset mean.

A frame is written as three letters, one per axis, each from ``R L U D F B`` (right, left, up,
down, forward, back). The letters are *viewer-centric*: picture a viewer looking at the object,
so "F" is the viewer's looking direction (into the screen) and "B" points back toward the viewer.
In these letters ``R × U = B``, so a frame is right-handed when its axes' world directions have
determinant +1.

Common frames:

=========  ================================================================
``RDF``    COLMAP / OpenCV capture data (what most 3DGS trainers write).
``RUB``    OpenGL, glTF (+Y up, the asset's front faces +Z, toward the viewer) and Y-up USD.
``RFU``    Blender and Z-up USD (+Z up, +Y away from the viewer).
=========  ================================================================
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_DIRECTIONS: dict[str, tuple[int, int, int]] = {
    "R": (1, 0, 0),
    "L": (-1, 0, 0),
    "U": (0, 1, 0),
    "D": (0, -1, 0),
    "B": (0, 0, 1),
    "F": (0, 0, -1),
}
_WORDS = {"R": "right", "L": "left", "U": "up", "D": "down", "F": "forward", "B": "back"}


@dataclass(frozen=True)
class CoordinateFrame:
    """A frame named by three viewer-centric letters, e.g. ``CoordinateFrame("RDF")``."""

    code: str

    def __post_init__(self) -> None:
        code = str(self.code).upper()
        object.__setattr__(self, "code", code)
        if len(code) != 3 or any(c not in _DIRECTIONS for c in code):
            raise ValueError(
                f"coordinate frame {self.code!r}: expected three letters from R L U D F B, "
                "one per axis (e.g. 'RDF' for COLMAP, 'RUB' for glTF)"
            )
        if abs(round(float(np.linalg.det(self.axes)))) != 1:
            raise ValueError(
                f"coordinate frame {code!r}: two axes point along the same line; each axis needs its own direction"
            )

    @property
    def axes(self) -> np.ndarray:
        """``[3, 3]`` float64 matrix whose column i is the world direction of local axis i."""
        return np.array([_DIRECTIONS[c] for c in self.code], dtype=np.float64).T

    @property
    def right_handed(self) -> bool:
        """True when the frame is right-handed (determinant +1)."""
        return bool(np.linalg.det(self.axes) > 0)

    @property
    def up_axis(self) -> str | None:
        """``"X"``, ``"Y"`` or ``"Z"``: the axis that points up, or None when down or none does."""
        i = self.code.find("U")
        return None if i < 0 else "XYZ"[i]

    def describe(self) -> str:
        """A sentence such as ``"+x right, +y down, +z forward (right-handed)"``."""
        hand = "right-handed" if self.right_handed else "left-handed"
        return ", ".join(f"+{a} {_WORDS[c]}" for a, c in zip("xyz", self.code)) + f" ({hand})"

    def matrix_to(self, other: CoordinateFrame | str) -> np.ndarray:
        """``[3, 3]`` float64 matrix M with ``p_other = M @ p_self``; det(M) is +1 or -1."""
        other = as_frame(other)
        return other.axes.T @ self.axes

    def __str__(self) -> str:
        return self.code


COLMAP = CoordinateFrame("RDF")
GLTF = CoordinateFrame("RUB")


def as_frame(value: CoordinateFrame | str) -> CoordinateFrame:
    """Accept a frame or its three-letter code."""
    return value if isinstance(value, CoordinateFrame) else CoordinateFrame(value)
