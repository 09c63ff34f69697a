"""Names of the prims, attributes and metadata keys that make up an animus3d USD file.

A file we write looks like this (usda shown; usdc and usdz hold the same)::

    #usda 1.0
    (
        defaultPrim = "Asset"           upAxis = "Y"       metersPerUnit = 1
        timeCodesPerSecond = 24         framesPerSecond = 24     # always 24: time code = t · 24
        startTimeCode = 0               endTimeCode = 31
        fallbackPrimTypes = { token[] ParticleField3DGaussianSplat = ["Points"] }
        customLayerData = { dictionary animus3d = { string writer = "animus3d_io 0.1.0" } }
    )
    def Xform "Asset" (kind = "component")
    {
        def ParticleField3DGaussianSplat "Splats" (
            customData = { dictionary animus3d = {...} }
            prepend references = </Asset/FallbackPoints>   # brings points, widths, displayColor …
        ) { token visibility = "inherited" ... }
        def Points "FallbackPoints" { token visibility = "invisible" ... }   # same time samples
    }

The DCC fallback works through USD's ``fallbackPrimTypes``: a USD build that does not know
``ParticleField3DGaussianSplat`` (Blender 4.5, any OpenUSD before 26.03) treats the Splats prim as
a ``Points`` prim, whose ``points``/``widths``/``primvars`` it gets from the hidden
``FallbackPoints`` through the internal reference. A build that knows the schema draws the splats
and nothing else (``FallbackPoints`` is invisible). With ``fallback_purpose`` other than
``default`` the fallback is instead a visible ``FallbackPoints`` with that purpose, and no
reference or ``fallbackPrimTypes`` is written.

Importing this module imports nothing from ``pxr``.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from ...errors import MissingDependencyError

SPLAT_TYPE = "ParticleField3DGaussianSplat"
POINTS_TYPE = "Points"
ROOT_NAME_DEFAULT = "Asset"
SPLAT_PRIM = "Splats"
FALLBACK_PRIM = "FallbackPoints"

NAMESPACE = "animus3d"
"""Key of our dictionary in prim customData and customLayerData, and our attribute namespace."""

ENCODING_VERSION = 1

# Schema attribute names (UsdVol.ParticleField3DGaussianSplat, OpenUSD 26.11).
POSITIONS = "positions"
ORIENTATIONS = "orientations"
SCALES = "scales"
OPACITIES = "opacities"
SH_COEFFS = "radiance:sphericalHarmonicsCoefficients"
SH_DEGREE = "radiance:sphericalHarmonicsDegree"
PROJECTION_HINT = "projectionModeHint"
SORTING_HINT = "sortingModeHint"
EXTENT = "extent"
HALF_SUFFIX = "h"

PER_SPLAT = (POSITIONS, ORIENTATIONS, SCALES, OPACITIES)
"""Per-splat arrays whose length must be N at every time sample."""

UNIFORM_SPLAT_ATTRIBUTES = (SH_DEGREE, PROJECTION_HINT, SORTING_HINT, "orientation", "purpose", "doubleSided")
"""Uniform attributes of the splat prim: time samples on them are an error."""


# Our own attributes on the splat prim.
TIMES_ATTR = f"{NAMESPACE}:times"
"""double[]: the exact frame times in seconds, one per time code (restores irregular times)."""
EXTRAS_PREFIX = f"{NAMESPACE}:extras:"
FIELD_PREFIX = f"{NAMESPACE}:motionField:"
FIELD_CONFIG = f"{FIELD_PREFIX}config"
FIELD_ARRAY_NAMES = f"{FIELD_PREFIX}arrayNames"
FIELD_VERSION = f"{FIELD_PREFIX}version"
FIELD_TRANSFORM = f"{FIELD_PREFIX}transform"
FIELD_ARRAY_PREFIX = f"{FIELD_PREFIX}arrays:"
FIELD_SCHEMA = "Animus3DMotionFieldAPI"

# customData keys on arrays we author (original name, shape, dtype).
KEY_NAME = f"{NAMESPACE}:name"
KEY_SHAPE = f"{NAMESPACE}:shape"
KEY_DTYPE = f"{NAMESPACE}:dtype"

TIME_CODES_PER_SECOND = 24.0
"""timeCodesPerSecond and framesPerSecond of every stage we write; frame k's time code is
``times[k] · 24``. Blender (4.5 and 5.3) and other DCCs show time code c at frame c and play at the
scene's frame rate (24 by default) whatever the stage says, so codes in 1/24 s play at the asset's
speed there, and every reader that honours timeCodesPerSecond gets the same seconds."""

FALLBACK_PRIM_TYPES = {SPLAT_TYPE: [POINTS_TYPE]}
"""The stage's ``fallbackPrimTypes``: what a USD build without the splat schema reads the splat prim as."""

EXTENT_SIGMAS = 3.0
"""The authored extent covers every splat's 3σ ellipsoid (99.7 % of its kernel's support)."""

_IDENT = re.compile(r"[^A-Za-z0-9_]")


def identifier(name: str, fallback: str = ROOT_NAME_DEFAULT) -> str:
    """A valid USD prim or property name made from ``name`` (``"my walk.1"`` → ``"my_walk_1"``)."""
    out = _IDENT.sub("_", name.strip())
    if not out:
        return fallback
    return "_" + out if out[0].isdigit() else out


def sh_element_size(degree: int) -> int:
    """``elementSize`` of the SH primvar: the (d+1)² coefficients (float3, one per band and order) of one splat."""
    return (int(degree) + 1) ** 2


def half_name(attribute: str) -> str:
    """The half-precision twin of a schema attribute (``positions`` → ``positionsh``)."""
    return attribute + HALF_SUFFIX


MIN_USD_VERSION = (26, 3)
"""The oldest usd-core (``(major, minor)`` of ``pxr.Usd.GetVersion()``, i.e. usd-core 26.3) with the splat schema."""


def _version_text(version: Sequence[int]) -> str:
    """``(0, 25, 5)`` → ``25.5``, the way usd-core's releases on PyPI are numbered."""
    return ".".join(str(int(v)) for v in tuple(version)[1:3])


def check_usd_version(version: Sequence[int] | None = None) -> tuple[int, ...]:
    """Refuse a usd-core older than 26.3, which has no ``ParticleField3DGaussianSplat`` schema.

    Args:
        version: ``pxr.Usd.GetVersion()``-style ``(0, major, minor)``; None asks the installed
            ``pxr`` (and also checks that ``UsdVol.ParticleField3DGaussianSplat`` exists).

    Returns:
        The version checked.

    Raises:
        MissingDependencyError: the version is too old (or the schema is missing); the message
            names the installed version, the required one and the pip command that upgrades.
    """
    schema = True
    if version is None:
        from pxr import Usd, UsdVol

        version = tuple(Usd.GetVersion())
        schema = hasattr(UsdVol, "ParticleField3DGaussianSplat")
    version = tuple(int(v) for v in version)
    if len(version) < 3:
        raise ValueError(f"USD version {version!r}: expected (0, major, minor) as pxr.Usd.GetVersion() gives")
    need = ".".join(str(v) for v in MIN_USD_VERSION)
    if tuple(version[1:3]) < MIN_USD_VERSION or not schema:
        why = "which predates" if schema else "whose pxr.UsdVol lacks"
        raise MissingDependencyError(
            f"format 'usd': usd-core {_version_text(version)} is installed (pxr.Usd.GetVersion() = {version}), "
            f"{why} the UsdVol.ParticleField3DGaussianSplat schema that animus3d_io reads and writes Gaussian "
            f"splats with; usd-core >= {need} is required. Upgrade with: pip install -U 'usd-core>={need}'"
        )
    return version
