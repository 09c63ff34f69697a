"""Reader and writer options of the ``spz`` format (Niantic SPZ).

Kept apart from :mod:`.spz` so that ``animus3d formats`` and :func:`animus3d_io.save` can list and
check them without ``zstandard``. Parsing (from Python values or ``--option KEY=VALUE`` strings) is
:mod:`animus3d_io.options`'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from ..frame import CoordinateFrame
from ..options import FormatOptions, bad_value

SPZ_FRAMES = (
    "LDB", "RDB", "LUB", "RUB", "LDF", "RDF", "LUF", "RUF",
    "LBU", "RBU", "LFU", "RFU", "LBD", "RBD", "LFD", "RFD",
)  # fmt: skip
"""The 16 frames an SPZ file can be stored in, by their CoordinateSystem value 1..16: the axes the reference
library (``nianticlabs/spz``) gives each value when it converts. For values 9, 10, 15 and 16 those are not
the axes their names spell: the library names them LFD, RFD, LBU and RBU."""


@dataclass(frozen=True)
class SpzWriteOptions(FormatOptions):
    """How :func:`animus3d_io.formats.spz.write` encodes the file.

    Attributes:
        version: 4 (default; NGSP header and zstd streams, what splat-transform 3.10 writes; needs
            zstandard) or 3 (one gzip stream, for older readers).
        frame: the frame the file holds. RUB (default): the SPZ convention (three.js, Scaniverse);
            positions, rotations and SH are turned into it and no record is written. Another of SPZ's 16
            frames (e.g. RDF, which splat-transform 3.10 assumes of every SPZ) or asset (the asset's own,
            if SPZ names it) is stored with an SPZ_ADOBE_coordinate_system record saying so.
        fractional_bits: fractional bits of the 24-bit positions (4..23): resolution 2^-n, range
            ±2^(23-n); 12 (the reference's) gives steps of 2.4e-4 units within ±2048.
        sh1_bits: bits kept of each degree-1 SH coefficient (1..8; 5 in the reference).
        sh_rest_bits: bits kept of each degree-2 and degree-3 SH coefficient (1..8; 4 in the reference).
        sh_degree: keep SH bands up to this degree (0..3); none keeps all the asset has.
        antialiased: the header's antialiased (Mip-Splatting) flag; none takes it from the SPZ the asset
            was read from (metadata.provenance), else false.
        on_loss: what to do when the file cannot hold part of the asset (a motion, extras, values outside
            SPZ's ranges, units other than mm/cm/m/km, a linear colour space): warn (say what is lost, then
            write) or error (refuse to write).
        compression_level: the zstd level (1..22) of version 4, or the gzip level (1..9) of version 3; none:
            zstd 9 (the reference writer uses 12: its files are about 1.5 % smaller, and a save takes about
            1.7 times as long; docs/formats_speed.md) and gzip 6 (the reference's). Lower levels write faster;
            reading is unaffected. zstd runs on every CPU; the bytes do not depend on how many there are.
    """

    FORMAT: ClassVar[str] = "SPZ"
    ROLE: ClassVar[str] = "writer"

    version: Literal[4, 3] = 4
    frame: Literal["asset"] | CoordinateFrame = CoordinateFrame("RUB")
    fractional_bits: int = 12
    sh1_bits: int = 5
    sh_rest_bits: int = 4
    sh_degree: int | None = None
    antialiased: bool | None = None
    on_loss: Literal["warn", "error"] = "warn"
    compression_level: int | None = None

    def check(self) -> None:
        if isinstance(self.frame, CoordinateFrame) and self.frame.code not in SPZ_FRAMES:
            raise bad_value(
                type(self), "frame", self.frame.code, f"SPZ stores only the frames {', '.join(SPZ_FRAMES)}, or asset"
            )
        if not 4 <= self.fractional_bits <= 23:
            raise bad_value(type(self), "fractional_bits", self.fractional_bits, "must be an integer in 4..23")
        for name in ("sh1_bits", "sh_rest_bits"):
            if not 1 <= getattr(self, name) <= 8:
                raise bad_value(type(self), name, getattr(self, name), "must be an integer in 1..8")
        top, codec = (22, "zstd") if self.version == 4 else (9, "gzip")
        if self.compression_level is not None and not 1 <= self.compression_level <= top:
            reason = f"must be an integer in 1..{top} for version {self.version} ({codec})"
            raise bad_value(type(self), "compression_level", self.compression_level, reason)
        if self.sh_degree is not None and not 0 <= self.sh_degree <= 3:
            raise bad_value(type(self), "sh_degree", self.sh_degree, "must be 0, 1, 2 or 3")


@dataclass(frozen=True)
class SpzReadOptions(FormatOptions):
    """Options of :func:`animus3d_io.formats.spz.read`.

    Attributes:
        assume_frame: the frame the data is in (e.g. RDF), a label: no value moves; none uses the frame an
            SPZ_ADOBE_coordinate_system record gives, else RUB, the SPZ default. splat-transform 3.10
            writes its SPZ in RDF with no record: read those with assume_frame=RDF.
    """

    FORMAT: ClassVar[str] = "SPZ"
    ROLE: ClassVar[str] = "reader"

    assume_frame: CoordinateFrame | None = None
