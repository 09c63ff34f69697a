"""Reader and writer options of the ``fourdgs`` (``.4dgs``) format.

Kept apart from :mod:`.fourdgs_format` so that ``animus3d formats`` and :func:`animus3d_io.save` can list
and check them without the ``fourdgs`` package. Parsing (from Python values or ``--option KEY=VALUE``
strings) is :mod:`animus3d_io.options`'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from ..frame import CoordinateFrame
from ..options import FormatOptions, bad_value

Profile = Literal["fine", "default", "coarse"]
"""The quantisation profiles of fourdgs 0.6.0 (``fourdgs.quantization.PROFILES``)."""


@dataclass(frozen=True)
class FourdgsWriteOptions(FormatOptions):
    """How :func:`animus3d_io.formats.fourdgs_format.write` encodes the file.

    Attributes:
        profile: the fourdgs quantisation profile: fine (default) bounds the position error by 0.02 x the
            median sigma, sigma by 0.5 %, quaternion components by 5e-4, colour and opacity by 1/510; default
            and coarse are 2.5 and 10 times coarser for positions (docs/formats/fourdgs.md has the table).
        keyframe_every: an animated asset is written as keyframe-delta: a keyframe every this many frames,
            deltas between (1: every frame a keyframe).
        delta_mode: what a delta references: chained (the previous frame; smaller) or keyframe (its keyframe;
            every seek decodes at most two chunks).
        on_loss: what to do when the file cannot hold part of the asset (SH above degree 0 in an animated
            asset, colours outside 0..1, metadata a keyframe-delta file has no place for): warn (say what is
            lost, then write) or error (refuse to write).
    """

    FORMAT: ClassVar[str] = "4dgs"
    ROLE: ClassVar[str] = "writer"

    profile: Profile = "fine"
    keyframe_every: int = 8
    delta_mode: Literal["chained", "keyframe"] = "chained"
    on_loss: Literal["warn", "error"] = "warn"

    def check(self) -> None:
        if not 1 <= self.keyframe_every <= 1_000_000:
            raise bad_value(type(self), "keyframe_every", self.keyframe_every, "must be an integer in 1..1000000")


@dataclass(frozen=True)
class FourdgsReadOptions(FormatOptions):
    """Options of :func:`animus3d_io.formats.fourdgs_format.read`.

    Attributes:
        assume_frame: the coordinate frame the data is in (e.g. RDF, RUB), a label: no value moves;
            none uses the frame the file records (our animus3d:frame key, else fourdgs's coordinate_system
            key), else RDF, the 3DGS convention.
        varying: what to do when a keyframe-delta file changes a gaussian's colour between frames, which a
            baked motion cannot carry: canonical (keep the first frame's colour, with a warning) or error.
    """

    FORMAT: ClassVar[str] = "4dgs"
    ROLE: ClassVar[str] = "reader"

    assume_frame: CoordinateFrame | None = None
    varying: Literal["canonical", "error"] = "canonical"
