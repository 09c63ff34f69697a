"""Splat formats we recognise but do not read yet, so that their files fail with a message naming them.

Without these checks a PlayCanvas compressed PLY reads as a 3DGS PLY that is "missing required
properties: x, y, z …", and a PlayCanvas SOG ``meta.json`` reads as a PLY-sequence manifest that
lacks "'format'". Both are refused with a :class:`~animus3d_io.errors.FormatError` that names the
file, says which format it is, and gives the `splat-transform` command that converts it to a
3DGS PLY (``npm install -g @playcanvas/splat-transform``).

Detection looks only at what the reader has already parsed (the PLY header, the JSON object),
never at a file name.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FormatError

if TYPE_CHECKING:
    from .ply_header import PlyHeader

PLAYCANVAS_PACKED = ("packed_position", "packed_rotation", "packed_scale", "packed_color")
"""The uint32 vertex properties of a PlayCanvas compressed PLY (positions, rotations, scales, RGBA)."""

SOG_KEYS = ("means", "scales", "quats", "sh0")
"""Top-level keys every SOG ``meta.json`` has (versions 1 to 3), each an object naming its images."""


def _convert_hint(source: str, out: str) -> str:
    return f"convert it to a 3DGS PLY first with `splat-transform {shlex.quote(source)} {shlex.quote(out)}`"


def playcanvas_compressed_error(header: PlyHeader, path: Path) -> FormatError | None:
    """The error for a PlayCanvas (SuperSplat / splat-transform) compressed PLY, or None for any other PLY.

    Such a file has an element ``chunk`` (per 256 splats: ``min_x … max_z`` position bounds,
    scale bounds and, in newer files, colour bounds), an element ``vertex`` with the uint32
    properties of :data:`PLAYCANVAS_PACKED`, and optionally an element ``sh`` of uchar
    ``f_rest_*``. Any ``packed_*`` property of that list in the ``vertex`` element marks it.
    """
    vertex = header.element("vertex")
    if vertex is None:
        return None
    packed = [p.name for p in vertex.properties if p.name in PLAYCANVAS_PACKED]
    if not packed:
        return None
    found = [f"element 'vertex' × {vertex.count} with {', '.join(packed)}"]
    found += [f"element {e.name!r} × {e.count}" for e in header.elements if e.name in ("chunk", "sh")]
    stem = path.name[: -len(".compressed.ply")] if path.name.lower().endswith(".compressed.ply") else None
    out = f"{stem}.ply" if stem else f"{path.stem}.3dgs.ply"
    return FormatError(
        f"PlayCanvas compressed PLY: not supported yet ({'; '.join(found)}); {_convert_hint(path.name, out)}", path=path
    )


def is_sog_meta(data: Any) -> bool:
    """True for a JSON object with every key of :data:`SOG_KEYS` (a SOG ``meta.json``)."""
    return isinstance(data, dict) and all(key in data for key in SOG_KEYS)


def sog_meta_error(data: Any, path: Path) -> FormatError | None:
    """The error for a PlayCanvas SOG ``meta.json`` (already parsed as ``data``), or None."""
    if not is_sog_meta(data):
        return None
    version = data.get("version", 1)  # version 1 (the first "SOGS") had no version key
    lists = [data[key].get("files") for key in SOG_KEYS if isinstance(data[key], dict)]
    files = [f for names in lists if isinstance(names, list) for f in names if isinstance(f, str)]
    images = f", images {', '.join(files[:3])}{' …' if len(files) > 3 else ''}" if files else ""
    count = f", {data['count']} splats" if isinstance(data.get("count"), int) else ""
    return FormatError(
        f"SOG (PlayCanvas) meta.json: not supported yet (version {version!r}{count}{images}); "
        f"{_convert_hint(path.name, (path.parent.name or 'scene') + '.ply')}",
        path=path,
    )
