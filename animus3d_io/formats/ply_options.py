"""Reader and writer options of the ``ply`` and ``ply-sequence`` formats.

Kept apart from :mod:`.ply` and :mod:`.ply_sequence` so that ``animus3d formats`` and
:func:`animus3d_io.save` can list and check them without plyfile or jsonschema. Parsing (from
Python values or ``--option KEY=VALUE`` strings) is :mod:`animus3d_io.options`'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from ..frame import CoordinateFrame
from ..options import FormatOptions

PlyFrame = Literal["RDF", "asset"]
"""Where a PLY writer puts the data: ``RDF`` (the 3DGS convention every PLY consumer assumes) or ``asset``
(the asset's own frame, unchanged)."""


@dataclass(frozen=True)
class PlyWriteOptions(FormatOptions):
    """How :func:`animus3d_io.formats.ply.write` encodes the file.

    Attributes:
        ascii: write text rows (format ascii 1.0) instead of binary little-endian; the values are
            the same (9 significant digits for float32).
        frame: the coordinate frame the file holds. RDF (default): x right, y down, z forward, the
            COLMAP/3DGS convention that every PLY consumer (SuperSplat, Spark, splat-transform, trainers)
            assumes; positions, rotations, SH and nx/ny/nz normals are rotated into it. asset: the asset's
            own frame, unchanged, for our own reader. Either way a comment line records the frame written.
    """

    FORMAT: ClassVar[str] = "PLY"
    ROLE: ClassVar[str] = "writer"

    ascii: bool = False
    frame: PlyFrame = "RDF"


@dataclass(frozen=True)
class PlyReadOptions(FormatOptions):
    """Options of :func:`animus3d_io.formats.ply.read`.

    Attributes:
        assume_frame: the coordinate frame the data is in (e.g. RDF, RUB), a label: no value moves;
            none uses the frame our writer recorded in the header, else RDF (COLMAP), since PLY
            records none. load(..., to_frame=CODE) converts after reading.
    """

    FORMAT: ClassVar[str] = "PLY"
    ROLE: ClassVar[str] = "reader"

    assume_frame: CoordinateFrame | None = None


@dataclass(frozen=True)
class PlySequenceWriteOptions(FormatOptions):
    """How :func:`animus3d_io.formats.ply_sequence.write` encodes each frame's PLY.

    Attributes:
        ascii: write every PLY (canonical and frames) as ASCII instead of binary little-endian.
        frame: the coordinate frame of every PLY and of the manifest. RDF (default): the COLMAP/3DGS
            convention that every PLY consumer assumes; positions, rotations, SH and nx/ny/nz normals
            are rotated into it. asset: the asset's own frame, unchanged. The manifest and each file's
            comment record the frame written.
    """

    FORMAT: ClassVar[str] = "PLY sequence"
    ROLE: ClassVar[str] = "writer"

    ascii: bool = False
    frame: PlyFrame = "RDF"


@dataclass(frozen=True)
class PlySequenceReadOptions(FormatOptions):
    """Options of :func:`animus3d_io.formats.ply_sequence.read`.

    Attributes:
        assume_frame: the coordinate frame the data is in, a label overriding the one the manifest
            records (none: the manifest's, else RDF); no value moves.
        varying: what to do when a frame changes SH colours or extra properties, which a baked
            motion cannot carry: error (refuse) or canonical (keep the canonical's, with a warning).
    """

    FORMAT: ClassVar[str] = "PLY sequence"
    ROLE: ClassVar[str] = "reader"

    assume_frame: CoordinateFrame | None = None
    varying: Literal["error", "canonical"] = "error"
