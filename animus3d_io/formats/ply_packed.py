"""The PlayCanvas compressed PLY codec: header layout, size checks, and packing to and from splats.

A compressed PLY (SuperSplat, splat-transform ``*.compressed.ply``) is a binary PLY with three
elements, in this order:

- ``chunk`` × ⌈N / 256⌉, float: per run of 256 splats, the bounds ``min_x min_y min_z max_x
  max_y max_z`` of the positions, ``min_scale_x … max_scale_z`` of log σ, and, in newer files,
  ``min_r min_g min_b max_r max_g max_b`` of the colours ``0.5 + SH_C0·DC``;
- ``vertex`` × N, four uint each: ``packed_position`` and ``packed_scale`` (11, 10 and 11 bits for
  x, y, z, from bit 31 down: a fraction of the chunk's range), ``packed_rotation`` (2 bits: which
  of w, x, y, z is largest in magnitude, made positive; then the other three in w, x, y, z order,
  10 bits each, as ``(q·√2/2 + 0.5)``), ``packed_color`` (8 bits each of r, g, b as fractions of the
  colour bounds, or of 0..1 in files without them, and α);
- optionally ``sh`` × N, uchar ``f_rest_0 …`` (9, 24 or 45, channel-major as in a 3DGS PLY):
  byte b is the coefficient ``8·((b + 0.5)/256 − 0.5)``, with 0 and 255 standing for −4 and +4.

:mod:`animus3d_io.formats.ply` reads these files through its one entry point (it dispatches here
when the vertex element has a ``packed_*`` property); :mod:`animus3d_io.formats.ply_compressed`
writes them. Every count is checked against the file's length before anything is read, and every
problem is a located :class:`~animus3d_io.errors.FormatError` (file, element, row, property, value).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..accel import kernel_lock, kernels
from ..activations import SH_C0, log_scale
from ..errors import FormatError, Problem
from ..splats import Splats
from .ply_header import ELEMENT, F_REST_DEGREE, PACKED, PlyElementHeader, PlyHeader, f_rest_names
from .value_checks import unit_quats

CHUNK = "chunk"
SH = "sh"
CHUNK_SIZE = 256
"""Splats per chunk."""

POSITION_BOUNDS = ("min_x", "min_y", "min_z", "max_x", "max_y", "max_z")
SCALE_BOUNDS = ("min_scale_x", "min_scale_y", "min_scale_z", "max_scale_x", "max_scale_y", "max_scale_z")
COLOR_BOUNDS = ("min_r", "min_g", "min_b", "max_r", "max_g", "max_b")
"""Chunk properties: positions and log σ always; colours in files written since 2024."""

XYZ_BITS = (11, 10, 11)
"""Bits of x, y and z in ``packed_position`` and ``packed_scale`` (x in the top bits)."""

LOG_SCALE_LIMIT = 20.0
"""log σ is clamped to ±20 before its chunk bounds are taken (as splat-transform does), so one σ = 0
cannot spend a whole chunk's precision; the writer warns when it clamps."""

SH_LIMIT = 4.0
"""SH bytes cover [−4, 4]; the writer warns about coefficients beyond."""


def is_packed(header: PlyHeader) -> bool:
    """True when the vertex element has a ``packed_*`` property (a compressed PLY)."""
    vertex = header.element(ELEMENT)
    return vertex is not None and any(p.name in PACKED for p in vertex.properties)


# ----------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class PackedLayout:
    """Where a compressed PLY's elements are and what they hold.

    Attributes:
        chunk: the ``chunk`` element.
        vertex: the ``vertex`` element.
        sh: the ``sh`` element, or None (SH degree 0).
        sh_degree: d, from the ``sh`` property count.
        color_bounds: True when the chunks carry ``min_r … max_b``.
        offsets: byte offset of each element's first row, counted from the first body byte.
    """

    chunk: PlyElementHeader
    vertex: PlyElementHeader
    sh: PlyElementHeader | None
    sh_degree: int
    color_bounds: bool
    offsets: dict[str, int]


def _error(
    path: Path,
    message: str,
    element: str | None = None,
    *,
    index: int | None = None,
    attribute: str | None = None,
    value: object = None,
) -> FormatError:
    return FormatError(message, path=path, element=element, index=index, attribute=attribute, value=value)


def layout_errors(header: PlyHeader, path: Path) -> tuple[PackedLayout | None, list[FormatError]]:
    """Check a compressed PLY's header: encoding, elements, property names and types, counts.

    Returns:
        The layout (None when there is an error) and every error found.
    """
    errors: list[FormatError] = []
    if header.encoding == "ascii":
        errors.append(_error(path, "a PlayCanvas compressed PLY must be binary, not 'format ascii'"))
    chunk, vertex, sh = header.element(CHUNK), header.element(ELEMENT), header.element(SH)
    if chunk is None or vertex is None:
        listed = ", ".join(f"{e.name!r} × {e.count}" for e in header.elements)
        return None, errors + [
            _error(path, f"a PlayCanvas compressed PLY has elements 'chunk' and 'vertex' (elements: {listed})")
        ]
    for element in header.elements:
        for p in element.properties:
            if p.list_count is not None:
                errors.append(
                    _error(path, "list properties have no place in a compressed PLY", element.name, attribute=p.name)
                )
    names = {p.name: p for p in vertex.properties}
    missing = [n for n in PACKED if n not in names]
    if missing:
        errors.append(_error(path, f"missing packed properties: {', '.join(missing)}", ELEMENT))
    errors += [
        _error(path, f"type {names[n].type_name!r}: a packed property must be 'uint'", ELEMENT, attribute=n)
        for n in PACKED
        if n in names and names[n].list_count is None and names[n].dtype != "u4"
    ]
    chunk_props = {p.name: p for p in chunk.properties}
    has_color = any(n in chunk_props for n in COLOR_BOUNDS)
    wanted = POSITION_BOUNDS + SCALE_BOUNDS + (COLOR_BOUNDS if has_color else ())
    missing = [n for n in wanted if n not in chunk_props]
    if missing:
        errors.append(_error(path, f"missing chunk bounds: {', '.join(missing)}", CHUNK))
    errors += [
        _error(path, f"type {chunk_props[n].type_name!r}: chunk bounds must be float or double", CHUNK, attribute=n)
        for n in wanted
        if n in chunk_props and chunk_props[n].list_count is None and chunk_props[n].dtype not in ("f4", "f8")
    ]
    need = -(-vertex.count // CHUNK_SIZE)
    if chunk.count != need:
        errors.append(
            _error(
                path,
                f"the header declares {chunk.count} chunks for {vertex.count} splats; a compressed PLY has "
                f"⌈{vertex.count} / {CHUNK_SIZE}⌉ = {need} ({CHUNK_SIZE} splats per chunk)",
                CHUNK,
                value=chunk.count,
            )
        )
    degree = 0
    if sh is not None:
        rest = [p for p in sh.properties if p.name.startswith("f_rest_")]
        found = F_REST_DEGREE.get(len(rest))
        if found is None or found == 0:
            errors.append(
                _error(
                    path,
                    f"{len(rest)} f_rest properties: a compressed PLY's sh element has 9, 24 or 45",
                    SH,
                    value=len(rest),
                )
            )
        else:
            degree = found
            absent = [n for n in f_rest_names((degree + 1) ** 2 - 1) if n not in {p.name for p in rest}]
            if absent:
                errors.append(
                    _error(path, f"f_rest properties are not numbered 0..{len(rest) - 1}", SH, attribute=absent[0])
                )
            errors += [
                _error(path, f"type {p.type_name!r}: SH bytes must be 'uchar'", SH, attribute=p.name)
                for p in rest
                if p.list_count is None and p.dtype != "u1"
            ]
        if sh.count != vertex.count:
            errors.append(
                _error(
                    path,
                    f"the header declares {sh.count} SH rows for {vertex.count} splats; there is one per splat",
                    SH,
                    value=sh.count,
                )
            )
    if errors:
        return None, errors
    offsets: dict[str, int] = {}
    at = 0
    for element in header.elements:
        offsets[element.name] = at
        at += element.count * element.min_row_bytes()
    return PackedLayout(chunk, vertex, sh, degree, has_color, offsets), []


def size_errors(header: PlyHeader, path: Path, file_size: int) -> list[FormatError]:
    """The elements' declared rows checked against the bytes the file holds, before anything is read.

    The first element that does not fit gives a ``truncated`` error at its first missing row and
    property.
    """
    held = max(file_size - header.body_offset, 0)
    at = 0
    for element in header.elements:
        row = element.min_row_bytes()
        need = element.count * row
        if at + need > held:
            left = max(held - at, 0)
            r, inside = divmod(left, row) if row else (0, 0)
            prop, offset = (element.properties[0].name if element.properties else None), 0
            for p in element.properties:
                size = np.dtype(p.dtype).itemsize
                if inside < offset + size:
                    prop = p.name
                    break
                offset += size
            return [
                _error(
                    path,
                    f"truncated: the header declares {element.count} rows of {row} bytes ({need} bytes) but only "
                    f"{left} bytes of this element follow",
                    element.name,
                    index=int(r),
                    attribute=prop,
                )
            ]
        at += need
    return []


def notes(header: PlyHeader, path: Path) -> list[FormatError]:
    """What a read leaves out: other elements, other vertex properties, bytes after the last row."""
    layout, _ = layout_errors(header, path)
    if layout is None:
        return []
    out = [
        _error(path, f"element with {e.count} rows is not splat data and is not read", e.name)
        for e in header.elements
        if e.name not in (CHUNK, ELEMENT, SH)
    ]
    out += [
        _error(path, "not a packed splat property; not read", ELEMENT, attribute=p.name)
        for p in layout.vertex.properties
        if p.name not in PACKED
    ]
    used = sum(e.count * e.min_row_bytes() for e in header.elements)
    extra = path.stat().st_size - header.body_offset - used
    if extra > 0:
        out.append(_error(path, f"{extra} bytes follow the last row declared by the header and are not read"))
    return out


def checked_layout(path: Path, header: PlyHeader) -> PackedLayout:
    """The layout after every header and size check; raises the first :class:`FormatError` found."""
    layout, errors = layout_errors(header, path)
    if not errors:
        errors = size_errors(header, path, path.stat().st_size)
    if errors or layout is None:
        raise errors[0] if errors else _error(path, "no compressed-PLY layout in the header")
    return layout


# ----------------------------------------------------------------------------------------- decode
def _unorm(words: np.ndarray, shift: int, bits: int) -> np.ndarray:
    return ((words >> np.uint32(shift)) & np.uint32((1 << bits) - 1)).astype(np.float64) / ((1 << bits) - 1)


def _chunk_views(values: np.ndarray) -> list[np.ndarray]:
    """``values`` ``[N, D]`` as ``[C, 256, D]`` (the whole chunks) and ``[1, r, D]`` (the last, shorter one) views."""
    n, full = values.shape[0], values.shape[0] - values.shape[0] % CHUNK_SIZE
    views = [values[:full].reshape(-1, CHUNK_SIZE, values.shape[1])] if full else []
    if full < n:
        views.append(values[full:].reshape(1, n - full, values.shape[1]))
    return views


def _lerp3(lo: np.ndarray, hi: np.ndarray, words: np.ndarray) -> np.ndarray:
    """x, y, z of 11/10/11-bit fractions of the per-chunk bounds ``lo``/``hi`` [C, 3] (float64)."""
    t = np.stack([_unorm(words, 21, 11), _unorm(words, 11, 10), _unorm(words, 0, 11)], axis=1)
    return _lerp_chunks(lo, hi, t)


def _lerp_chunks(lo: np.ndarray, hi: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``lo·(1 − t) + hi·t`` per row of ``t`` [N, 3], each row with the bounds [C, 3] of its chunk."""
    out = np.empty_like(t)
    at = 0
    for part, dest in zip(_chunk_views(t), _chunk_views(out)):
        c = part.shape[0]
        low, high = lo[at : at + c, None, :], hi[at : at + c, None, :]
        np.multiply(low, 1.0 - part, out=dest)
        dest += high * part
        at += c
    return out


_ROTATION_FIELD = (np.arange(1024, dtype=np.float64) / 1023 - 0.5) * np.sqrt(2.0)
"""Each 10-bit ``packed_rotation`` field as its component ``(v/1023 − 0.5)·√2``."""


def unpack_rotation(words: np.ndarray) -> np.ndarray:
    """``[N, 4]`` float64 quaternions (w, x, y, z) of the 2+10+10+10-bit ``packed_rotation`` words ``[N]``."""
    largest = (words >> np.uint32(30)).astype(np.uint8)
    small = np.empty((words.shape[0], 3), np.float64)
    for j, shift in enumerate((20, 10, 0)):
        small[:, j] = _ROTATION_FIELD[(words >> np.uint32(shift)) & np.uint32(0x3FF)]
    derived = np.sqrt(np.maximum(0.0, 1.0 - np.einsum("ij,ij->i", small, small)))
    q = np.empty((words.shape[0], 4), np.float64)
    for c in range(4):  # component c is small[c] after the largest, small[c − 1] before it
        before = small[:, c] if c < 3 else derived
        after = small[:, c - 1] if c > 0 else derived
        q[:, c] = np.where(largest == c, derived, np.where(largest > c, before, after))
    return q


DECODE_ROWS = 64 * CHUNK_SIZE
"""Splats decoded per pass (whole chunks): 16,384, whose temporaries stay in cache."""

THREADS = max(1, min(4, os.cpu_count() or 1))
"""Blocks encoded or decoded at once, in threads: numpy releases the GIL inside each operation, and every block
writes rows of its own (1M splats at SH degree 3 on 2 cores: about 1.6 times as fast as one thread)."""


def decode_sh_bytes(data: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """SH coefficients (float32, ``data``'s shape) of the uint8 bytes ``data``: 0 → −4, 255 → +4, else
    ``8·((b + 0.5)/256 − 0.5)``, computed as ``b/32 − 3.984375`` in float32 (exact: the table's values)
    into ``out`` if given."""
    codes = np.asarray(data, np.uint8)
    if out is None:
        out = np.empty(codes.shape, np.float32)
    np.multiply(codes, np.float32(1.0 / 32.0), out=out, dtype=np.float32)
    out += np.float32(1.0 / 64.0 - 4.0)
    out[codes == 0] = -SH_LIMIT
    out[codes == 255] = SH_LIMIT
    return out


def _read_elements(path: Path, header: PlyHeader, layout: PackedLayout) -> dict[str, np.ndarray]:
    out = {}
    with open(path, "rb") as fh:
        for element in (layout.chunk, layout.vertex, layout.sh):
            if element is None:
                continue
            fh.seek(header.body_offset + layout.offsets[element.name])
            if element is layout.sh and all(p.dtype == "u1" for p in element.properties):
                width = len(element.properties)  # all bytes: read as one [N, width] block, columns by name
                rows = np.fromfile(fh, dtype=np.uint8, count=element.count * width).reshape(-1, width)
            else:
                rows = np.fromfile(fh, dtype=element.dtype(header.byte_order), count=element.count)
            if rows.shape[0] != element.count:  # the file shrank since its size was checked
                raise _error(path, "truncated while reading", element.name, index=int(rows.shape[0]))
            out[element.name] = rows
    return out


def _first_bad(
    path: Path, ok: np.ndarray, element: str, attribute: str, values: np.ndarray, message: str
) -> FormatError:
    bad = np.flatnonzero(~ok.reshape(ok.shape[0], -1).all(axis=1))
    row = int(bad[0])
    value = values[row]
    return _error(
        path,
        f"{message} ({bad.size} row{'s' if bad.size != 1 else ''} in all)",
        element,
        index=row,
        attribute=attribute,
        value=value.tolist() if np.ndim(value) else float(value),
    )


def read_splats(path: str | Path, header: PlyHeader) -> Splats:
    """The splats of a compressed PLY whose header is ``header``.

    The rows are decoded in blocks of :data:`DECODE_ROWS` (whole chunks), each while its temporaries sit
    in cache. When a block holds a value that does not decode (a position or σ beyond float32), the
    whole-array checks run to name the first bad row of the first check that fails.

    Raises:
        FormatError: a header or size problem (:func:`checked_layout`), a non-finite chunk bound, or
            a σ or position that overflows float32; located by element, row and property.
    """
    path = Path(path)
    layout = checked_layout(path, header)
    rows = _read_elements(path, header, layout)
    chunks = rows[CHUNK]
    names = POSITION_BOUNDS + SCALE_BOUNDS + (COLOR_BOUNDS if layout.color_bounds else ())
    for name in names:
        column = chunks[name].astype(np.float64)
        finite = np.isfinite(column)
        if not finite.all():
            raise _first_bad(path, finite, CHUNK, name, column, "not finite: a chunk bound must be a number")
    bounds = {n: chunks[n].astype(np.float64) for n in names}

    def per_chunk(group: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:  # [C, 3] lows and highs
        return np.stack([bounds[g] for g in group[:3]], axis=1), np.stack([bounds[g] for g in group[3:]], axis=1)

    groups = {"position": per_chunk(POSITION_BOUNDS), "scale": per_chunk(SCALE_BOUNDS)}
    if layout.color_bounds:
        groups["color"] = per_chunk(COLOR_BOUNDS)
    vertex = rows[ELEMENT]
    words = {n: vertex[n] for n in PACKED}
    n = layout.vertex.count
    k = (layout.sh_degree + 1) ** 2
    rest = None
    if layout.sh is not None and k > 1:
        block = rows[SH]
        if block.dtype.names is None:  # [N, width] bytes: pick the f_rest columns in order
            index_of = {p.name: i for i, p in enumerate(layout.sh.properties)}
            picks = [index_of[name] for name in f_rest_names(k - 1)]
            rest = block if picks == list(range(block.shape[1])) else block[:, picks]
        else:
            rest = np.stack([block[name] for name in f_rest_names(k - 1)], axis=1)
    out = Splats(
        means=np.empty((n, 3), np.float32),
        quats=np.empty((n, 4), np.float32),
        scales=np.empty((n, 3), np.float32),
        opacities=np.empty(n, np.float32),
        sh=np.zeros((n, k, 3), np.float32),
    )
    fast = kernels("ply_packed_kernel")
    if fast is not None:  # the opt-in numba kernel: the same arrays in one pass
        packed = [np.ascontiguousarray(words[name], np.uint32) for name in PACKED]
        from ..validate import QUAT_NORM_TOLERANCE

        with kernel_lock:
            overflowed, not_unit = fast.decode(
                *packed,
                np.ascontiguousarray(np.stack([bounds[name] for name in names], axis=1)),
                layout.color_bounds,
                np.ascontiguousarray(rest if rest is not None else np.zeros((n, 0), np.uint8), np.uint8),
                SH_C0,
                QUAT_NORM_TOLERANCE,
                out.means, out.quats, out.scales, out.opacities, out.sh,
            )  # fmt: skip
        if overflowed:
            raise _value_error(path, words, groups)
        if not not_unit:  # as unit_quats would return them: every norm within the tolerance
            return out
        return out.replace(quats=unit_quats(out.quats, path=path, element=ELEMENT, attribute="packed_rotation"))
    blocks = [slice(start, min(start + DECODE_ROWS, n)) for start in range(0, n, DECODE_ROWS)]
    with ThreadPoolExecutor(THREADS) as pool:
        decoded = list(pool.map(lambda rows: _decode_block(out, rows, words, groups, rest), blocks))
    if not all(decoded):
        raise _value_error(path, words, groups)
    quats = unit_quats(out.quats, path=path, element=ELEMENT, attribute="packed_rotation")
    return out.replace(quats=quats)


def _decode_block(
    out: Splats,
    rows: slice,
    words: dict[str, np.ndarray],
    groups: dict[str, tuple[np.ndarray, np.ndarray]],
    rest: np.ndarray | None,
) -> bool:
    """Rows ``rows`` (from a chunk boundary) decoded into ``out``'s arrays; False if a position or σ overflows."""
    chunk = slice(rows.start // CHUNK_SIZE, -(-rows.stop // CHUNK_SIZE))

    def bounds(name: str) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = groups[name]
        return lo[chunk], hi[chunk]

    means = out.means[rows]
    means[...] = _lerp3(*bounds("position"), words["packed_position"][rows])
    with np.errstate(over="ignore"):
        scales = out.scales[rows]
        np.exp(_lerp3(*bounds("scale"), words["packed_scale"][rows]), out=scales, dtype=np.float64, casting="unsafe")
    if not (np.isfinite(means).all() and np.isfinite(scales).all()):
        return False
    color = words["packed_color"][rows]
    rgb = np.stack([_unorm(color, 24, 8), _unorm(color, 16, 8), _unorm(color, 8, 8)], axis=1)
    if "color" in groups:
        rgb = _lerp_chunks(*bounds("color"), rgb)
    sh = out.sh[rows]
    sh[:, 0, :] = (rgb - 0.5) / SH_C0
    if rest is not None:
        k = sh.shape[1]
        sh[:, 1:, :] = decode_sh_bytes(rest[rows]).reshape(-1, 3, k - 1).transpose(0, 2, 1)  # channel-major f_rest
    out.quats[rows] = unpack_rotation(words["packed_rotation"][rows])
    np.divide((color & np.uint32(0xFF)).astype(np.float32), np.float32(255.0), out=out.opacities[rows])
    return True


def _value_error(
    path: Path, words: dict[str, np.ndarray], groups: dict[str, tuple[np.ndarray, np.ndarray]]
) -> FormatError:
    """The located error of a file whose positions or σ do not all decode, checked over every row in order."""
    means = _lerp3(*groups["position"], words["packed_position"]).astype(np.float32)
    finite = np.isfinite(means)
    if not finite.all():
        return _first_bad(path, finite, ELEMENT, "packed_position", means, "the position overflows float32")
    log_sigma = _lerp3(*groups["scale"], words["packed_scale"])
    with np.errstate(over="ignore"):
        finite = np.isfinite(np.exp(log_sigma).astype(np.float32))
    return _first_bad(path, finite, ELEMENT, "packed_scale", log_sigma, "log σ overflows float32 σ")


# ----------------------------------------------------------------------------------------- encode
@dataclass(frozen=True)
class Packed:
    """A compressed PLY's arrays, ready to write.

    Attributes:
        chunks: ``[C, 18]`` float32 bounds in the order ``POSITION_BOUNDS + SCALE_BOUNDS + COLOR_BOUNDS``.
        words: ``[N, 4]`` uint32 in the order of :data:`PACKED`.
        sh: ``[N, 3(K−1)]`` uint8 ``f_rest_*`` bytes (channel-major), or ``[N, 0]``.
        clamped_scales: how many log σ values were clamped to ±:data:`LOG_SCALE_LIMIT`.
        clamped_sh: how many SH coefficients lay beyond ±:data:`SH_LIMIT`.
    """

    chunks: np.ndarray
    words: np.ndarray
    sh: np.ndarray
    clamped_scales: int
    clamped_sh: int


def _pack_unorm(t: np.ndarray, bits: int) -> np.ndarray:
    top = (1 << bits) - 1
    return np.clip(np.floor(t * top + 0.5), 0, top).astype(np.uint32)


def _bounds_and_fractions(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-chunk ``(min, max)`` of ``values`` [m, 3] (whole chunks from a chunk boundary) as float32 (what the file
    holds), and each row's ``(v − min)/(max − min)`` against its chunk's float32 bounds (0 where a range is empty)."""
    starts = np.arange(0, values.shape[0], CHUNK_SIZE)
    lo = np.minimum.reduceat(values, starts, axis=0).astype(np.float32)  # reduceat: much faster than min(axis=1)
    hi = np.maximum.reduceat(values, starts, axis=0).astype(np.float32)
    lo64 = lo.astype(np.float64)
    span = hi.astype(np.float64) - lo64
    safe = np.where(span > 0, span, 1.0)
    t = np.empty_like(values)
    at = 0
    for part, dest in zip(_chunk_views(values), _chunk_views(t)):
        chunk = slice(at, at + part.shape[0])
        np.subtract(part, lo64[chunk, None, :], out=dest)
        np.divide(dest, safe[chunk, None, :], out=dest)
        np.clip(dest, 0.0, 1.0, out=dest)
        np.copyto(dest, 0.0, where=~(span[chunk, None, :] > 0))
        at += part.shape[0]
    return lo, hi, t


def _pack3(t: np.ndarray) -> np.ndarray:
    return (
        (_pack_unorm(t[:, 0], 11) << np.uint32(21))
        | (_pack_unorm(t[:, 1], 10) << np.uint32(11))
        | _pack_unorm(t[:, 2], 11)
    )


def pack_rotation(quats: np.ndarray) -> np.ndarray:
    """``[N]`` uint32 2+10+10+10-bit words of unit quaternions ``[N, 4]`` (w, x, y, z)."""
    q = np.asarray(quats, np.float64)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = q / np.where(norm > 0, norm, 1.0)
    largest = np.argmax(np.abs(q), axis=1)
    q *= np.where(np.take_along_axis(q, largest[:, None], axis=1) < 0, -1.0, 1.0)
    word = largest.astype(np.uint32) << np.uint32(30)
    for j, shift in enumerate((20, 10, 0)):  # the j-th of the three others, in w, x, y, z order
        small = np.where(largest > j, q[:, j], q[:, j + 1]) * (np.sqrt(2.0) / 2.0) + 0.5
        word |= _pack_unorm(small, 10) << np.uint32(shift)
    return word


ENCODE_CHUNKS = 64
"""Chunks (of :data:`CHUNK_SIZE` splats) encoded per pass: 16,384 splats, whose temporaries stay in cache."""


def encode(splats: Splats, order: np.ndarray | None = None) -> Packed:
    """Pack splats into the arrays of a compressed PLY.

    Args:
        splats: N splats.
        order: ``[N]`` indices of the splats in file order (a permutation, e.g.
            :func:`~animus3d_io.formats.morton.morton_order`), or None to write them in their own order.
            Rows are gathered block by block, so the splats are never copied whole.
    """
    n = splats.count
    if order is not None and len(order) != n:
        raise ValueError(f"order has {len(order)} entries for {n} splats")
    k = splats.sh.shape[1]
    chunks = np.zeros((-(-n // CHUNK_SIZE), 18), np.float32)
    words = np.zeros((n, 4), np.uint32)
    sh = np.empty((n, 3 * (k - 1)), np.uint8)
    rows = ENCODE_CHUNKS * CHUNK_SIZE

    def block(start: int) -> tuple[int, int]:  # rows start.. of their own: blocks run in threads
        stop = min(start + rows, n)
        pick = slice(start, stop) if order is None else np.asarray(order[start:stop])
        bounds, scales_out, sh_out = _encode_block(splats, pick, words[start:stop], sh[start:stop])
        chunks[start // CHUNK_SIZE : start // CHUNK_SIZE + len(bounds)] = bounds
        return scales_out, sh_out

    with ThreadPoolExecutor(THREADS) as pool:
        counts = list(pool.map(block, range(0, n, rows)))
    return Packed(chunks, words, sh, sum(c[0] for c in counts), sum(c[1] for c in counts))


def _encode_block(
    splats: Splats, pick: slice | np.ndarray, words: np.ndarray, sh_bytes: np.ndarray
) -> tuple[np.ndarray, int, int]:
    """Rows ``pick`` (whole chunks, from a chunk boundary) into ``words`` [m, 4] and ``sh_bytes`` [m, 3(K−1)].

    Returns:
        ``(chunk bounds [c, 18] float32, clamped log σ count, clamped SH count)``.
    """
    m = words.shape[0]

    def rows(values: np.ndarray) -> np.ndarray:  # np.take gathers rows faster than fancy indexing
        return values[pick] if isinstance(pick, slice) else np.take(values, pick, axis=0)

    means = rows(splats.means).astype(np.float64)
    log_sigma = log_scale(rows(splats.scales)).astype(np.float64)
    clamped_scales = int(np.count_nonzero(np.abs(log_sigma) > LOG_SCALE_LIMIT))
    np.clip(log_sigma, -LOG_SCALE_LIMIT, LOG_SCALE_LIMIT, out=log_sigma)
    sh = rows(splats.sh)  # [m, K, 3] float32, in file order
    rgb = sh[:, 0, :].astype(np.float64) * SH_C0 + 0.5
    columns: list[np.ndarray] = []
    for slot, values in ((0, means), (2, log_sigma)):
        lo, hi, t = _bounds_and_fractions(values)
        words[:, slot] = _pack3(t)
        columns += [lo, hi]
    lo, hi, t = _bounds_and_fractions(rgb)
    columns += [lo, hi]
    alpha = _pack_unorm(rows(splats.opacities).astype(np.float64), 8)
    words[:, 3] = (
        (_pack_unorm(t[:, 0], 8) << np.uint32(24))
        | (_pack_unorm(t[:, 1], 8) << np.uint32(16))
        | (_pack_unorm(t[:, 2], 8) << np.uint32(8))
        | alpha
    )
    words[:, 1] = pack_rotation(rows(splats.quats))
    rest = sh[:, 1:, :].transpose(0, 2, 1).reshape(m, -1)  # channel-major f_rest, float32 (a copy)
    clamped_sh = int(np.count_nonzero(np.abs(rest) > SH_LIMIT))
    rest *= np.float32(32.0)  # (v/8 + ½)·256, truncated, in float32 as splat-transform does
    rest += np.float32(128.0)
    np.trunc(rest, out=rest)
    np.clip(rest, 0, 255, out=rest)
    sh_bytes[...] = rest
    return np.concatenate(columns, axis=1), clamped_scales, clamped_sh


# ------------------------------------------------------------------------------ validate / describe
def validate_file(path: Path, header: PlyHeader) -> list[Problem]:
    """Every format-level problem of a compressed PLY, as :class:`Problem` (nothing is raised)."""

    def problem(e: FormatError, severity: str = "error") -> Problem:
        where = f"ply.{e.element}" if e.element else "ply.header"
        if e.attribute is not None:
            where = f"{where}.{e.attribute}"
        return Problem(where, e.index, e.value, e.reason, severity=severity)

    layout, errors = layout_errors(header, path)
    if not errors:
        errors = size_errors(header, path, path.stat().st_size)
    if errors or layout is None:
        return [problem(e) for e in errors]
    found = [problem(w, "warning") for w in notes(header, path)]
    try:
        read_splats(path, header)
    except FormatError as exc:
        return [problem(exc)] + found
    return found


def describe(header: PlyHeader, path: Path) -> dict[str, str]:
    """Lines for ``animus3d info``: the chunk layout and the SH bytes."""
    layout, errors = layout_errors(header, path)
    if layout is None:
        return {"ply layout": f"PlayCanvas compressed PLY with errors: {errors[0].reason}"}
    bounds = "position, log σ and colour" if layout.color_bounds else "position and log σ (no colour bounds)"
    return {
        "ply layout": (
            f"PlayCanvas compressed: {layout.chunk.count} chunks of up to {CHUNK_SIZE} splats ({bounds} bounds), "
            f"{len(PACKED)} uint words per splat"
        ),
        "ply sh degree": f"{layout.sh_degree}" + (" (uchar bytes, element 'sh')" if layout.sh is not None else ""),
    }
