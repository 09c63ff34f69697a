"""Reader and writer options of the ``usd`` format.

Kept outside the :mod:`animus3d_io.formats.usd` package, whose import loads ``pxr``, so that
``animus3d formats`` and :func:`animus3d_io.save` can list and check them without usd-core.
Parsing (from Python values or ``--option KEY=VALUE`` strings) is :mod:`animus3d_io.options`'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

from ..options import FormatOptions

ProjectionHint = Literal["perspective", "tangential"]
"""Tokens of the schema's ``projectionModeHint``."""
SortingHint = Literal["zDepth", "cameraDistance", "rayHitDistance"]
"""Tokens of the schema's ``sortingModeHint``."""
FallbackPurpose = Literal["default", "proxy", "guide", "render"]
"""UsdGeom purposes of the ``UsdGeomPoints`` fallback prim."""


@dataclass(frozen=True)
class UsdWriteOptions(FormatOptions):
    """How :func:`animus3d_io.formats.usd.write` lays an asset out as a USD stage.

    Attributes:
        half: write the half-precision attributes (positionsh …) instead of the float ones;
            values beyond ±65504 are refused, never clamped.
        fallback: add the UsdGeomPoints sibling prim that DCCs without splat support import.
        up_axis: Y or Z forces an RUB (Y-up) or RFU (Z-up) stage; none keeps an RUB or RFU asset's
            frame and converts any other frame to RUB (positions, quaternions and SH are rotated).
        projection_hint: the schema's projectionModeHint.
        sorting_hint: the schema's sortingModeHint.
        fallback_purpose: the UsdGeom purpose of the fallback prim.
        root_name: the default prim's name; none uses the asset's name, else Asset.
    """

    FORMAT: ClassVar[str] = "USD"
    ROLE: ClassVar[str] = "writer"

    half: bool = False
    fallback: bool = True
    up_axis: Literal["Y", "Z"] | None = None
    projection_hint: ProjectionHint = "perspective"
    sorting_hint: SortingHint = "zDepth"
    fallback_purpose: FallbackPurpose = "default"
    root_name: str | None = None


@dataclass(frozen=True)
class UsdReadOptions(FormatOptions):
    """Options of :func:`animus3d_io.formats.usd.read`.

    Attributes:
        prim_path: which splat prim to read (animus3d info lists them); none reads the first one
            under the default prim, else the first anywhere, else a Points prim.
        bake_xform: apply the prim's local-to-world transform (a similarity) to the splats; when
            false a non-identity transform is ignored with a warning.
        isolate: read in a child process, so that a crash of OpenUSD's parser on a corrupt or hostile
            file becomes a located error instead of killing the caller (costs a process start).
    """

    FORMAT: ClassVar[str] = "USD"
    ROLE: ClassVar[str] = "reader"

    prim_path: str | None = None
    bake_xform: bool = False
    isolate: bool = False
