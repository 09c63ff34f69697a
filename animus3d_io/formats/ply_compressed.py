"""PlayCanvas compressed PLY (``*.compressed.ply``): the ``ply-compressed`` format's reader and writer.

Reading goes through the one PLY entry point: :func:`animus3d_io.formats.ply.read` recognises the
layout from its header (``packed_*`` vertex properties) and decodes it with
:mod:`animus3d_io.formats.ply_packed`, so ``load("scene.compressed.ply")`` needs no format name.
:func:`read` here is what ``format="ply-compressed"`` runs: the same, but it refuses a plain 3DGS PLY.

Writing (:func:`write`) packs the canonical splats as splat-transform 3.10 does: chunks of 256 with
position, log σ and colour bounds, 11/10/11-bit positions and scales, a 2+10+10+10-bit rotation and
RGBA8 per splat, SH as bytes. See ``docs/formats/ply_compressed.md`` for the layout and the error of
each attribute.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ..asset import Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame
from . import ply
from .morton import morton_order
from .ply_compressed_options import PlyCompressedWriteOptions
from .ply_header import ELEMENT, f_rest_names, read_header
from .ply_packed import (
    CHUNK,
    COLOR_BOUNDS,
    LOG_SCALE_LIMIT,
    PACKED,
    POSITION_BOUNDS,
    SCALE_BOUNDS,
    SH,
    SH_LIMIT,
    Packed,
    encode,
    is_packed,
)


def sniff(head: bytes, path: Path) -> bool:
    """True for a PLY whose header declares ``packed_*`` vertex properties (a compressed PLY)."""
    try:
        return is_packed(read_header(path))
    except (FormatError, OSError):
        return False


def read(path: str | Path, *, assume_frame: CoordinateFrame | str | None = None) -> SplatAsset:
    """Read a PlayCanvas compressed PLY (what ``load(path, format="ply-compressed")`` runs).

    Args:
        path: the file.
        assume_frame: as for :func:`animus3d_io.formats.ply.read` (a label; default: the frame our
            writer recorded, else RDF).

    Raises:
        FormatError: the file is not a compressed PLY (no ``packed_*`` vertex property), or is malformed.
    """
    path = Path(path)
    header = read_header(path)
    if not is_packed(header):
        raise FormatError(
            f"not a PlayCanvas compressed PLY: element '{ELEMENT}' has none of {', '.join(PACKED)} "
            "(read it as format 'ply')",
            path=path,
        )
    return ply.read(path, assume_frame=assume_frame)


def describe(path: str | Path) -> dict[str, str]:
    """Lines for ``animus3d info`` (the PLY header summary, with the chunk layout)."""
    return ply.describe(path)


def validate_file(path: str | Path) -> list[Problem]:
    """Every format-level problem of the file (see :func:`animus3d_io.formats.ply.validate_file`)."""
    return ply.validate_file(path)


def header_bytes(n: int, chunks: int, rest: int, metadata: Metadata) -> bytes:
    """The header of a compressed PLY of ``n`` splats, ``chunks`` chunks and ``rest`` SH bytes per splat."""
    lines = ["ply", "format binary_little_endian 1.0", *ply.tag_comments(metadata), f"element {CHUNK} {chunks}"]
    lines += [f"property float {name}" for name in POSITION_BOUNDS + SCALE_BOUNDS + COLOR_BOUNDS]
    lines.append(f"element {ELEMENT} {n}")
    lines += [f"property uint {name}" for name in PACKED]
    if rest:
        lines.append(f"element {SH} {n}")
        lines += [f"property uchar {name}" for name in f_rest_names(rest // 3)]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def _lost(asset: SplatAsset, packed: Packed, path: Path) -> list[str]:
    lost = []
    if asset.motion is not None:
        lost.append(
            f"the motion ({asset.motion.kind}): a compressed PLY holds only the canonical splats; save to a folder "
            "(format 'ply-sequence') to keep it"
        )
    if asset.splats.extras:
        lost.append(f"the extra properties {sorted(asset.splats.extras)} (a compressed PLY has no place for them)")
    if packed.clamped_scales:
        lost.append(
            f"{packed.clamped_scales} log σ value(s) beyond ±{LOG_SCALE_LIMIT:g} were clamped to it (σ outside "
            f"[e^−{LOG_SCALE_LIMIT:g}, e^{LOG_SCALE_LIMIT:g}])"
        )
    if packed.clamped_sh:
        lost.append(f"{packed.clamped_sh} SH coefficient(s) beyond ±{SH_LIMIT:g} were clamped to it")
    return lost


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write an asset's canonical splats as a PlayCanvas compressed PLY (the registry's writer entry point).

    Args:
        asset: the asset (its motion and extras are not stored: one warning says so).
        path: the final path; the data goes to ``stage.reserve(path)``.
        stage: the save's :class:`~animus3d_io.atomic.Stage`.
        **options: see :class:`~animus3d_io.formats.ply_compressed_options.PlyCompressedWriteOptions`
            (``frame``, ``order``).

    Raises:
        OptionError: an unknown option or a value that does not fit.
    """
    opts = PlyCompressedWriteOptions.parse(options, path=path)
    framed = ply.in_ply_frame(asset.replace(motion=None), opts.frame)
    splats = framed.splats.replace(extras={})
    order = morton_order(splats.means) if opts.order == "morton" else None
    packed = encode(splats, order)  # gathers the splats in file order block by block: no sorted copy
    lost = _lost(asset, packed, path)
    if lost:
        warnings.warn(f"{path}: not stored as given in a compressed PLY: {'; '.join(lost)}", stacklevel=3)
    head = header_bytes(splats.count, packed.chunks.shape[0], packed.sh.shape[1], framed.metadata)
    with open(stage.reserve(path), "wb") as fh:
        fh.write(head)
        fh.write(np.ascontiguousarray(packed.chunks, "<f4").tobytes())
        fh.write(np.ascontiguousarray(packed.words, "<u4").tobytes())
        fh.write(np.ascontiguousarray(packed.sh, np.uint8).tobytes())
