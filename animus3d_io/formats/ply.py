"""INRIA 3DGS PLY files: read any 3DGS PLY, write the reference layout.

Reading accepts ``binary_little_endian``, ``binary_big_endian`` and ``ascii`` files with the
properties in any order, SH degree 0–3 (inferred from the ``f_rest_*`` count, channel-major) and
any extra per-vertex properties, which land in :attr:`Splats.extras` with their dtype. Stored
values are raw (``log σ``, ``logit α``, unnormalised w,x,y,z quaternions) and are activated in
float64 by :mod:`animus3d_io.activations`.

Writing produces ``x y z nx ny nz f_dc_0..2 f_rest_* opacity scale_0..2 rot_0..3`` (float32,
binary little-endian unless ``ascii=True``) followed by the extras, plus ``comment animus3d …``
header lines that record the coordinate frame, colour space, units and name (other readers skip
comments). See ``docs/formats/ply.md``.

Before any body is read the header is parsed here and the declared row count is checked against
the file's length, so a corrupt count can never trigger a huge allocation. Binary bodies are then
read in cache-sized chunks straight from the file; ASCII bodies are parsed by plyfile.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..activations import exp_scale, log_scale, logit, normalize_quats, sigmoid
from ..asset import COLOR_SPACES, Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..splats import Splats

ELEMENT = "vertex"
MAX_HEADER_BYTES = 1 << 20
"""A header longer than this (1 MiB) is refused."""

ENCODINGS = ("ascii", "binary_little_endian", "binary_big_endian")
PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
"""PLY type names and their numpy codes (both spellings of the PLY spec)."""

_TYPE_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort",
               "i4": "int", "u4": "uint", "f4": "float", "f8": "double"}  # fmt: skip
NORMALS = ("nx", "ny", "nz")
REQUIRED = ("x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
            "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3")  # fmt: skip
"""Properties every 3DGS vertex element must have (``f_rest_*`` are optional: SH degree 0)."""

F_REST_DEGREE = {0: 0, 9: 1, 24: 2, 45: 3}
"""``f_rest`` count → SH degree: the count must be 3·((d+1)²−1)."""

TAG = "animus3d"
_CHUNK_BYTES = 1 << 20


# --------------------------------------------------------------------------------------- header
@dataclass(frozen=True)
class PlyProperty:
    """One property line: ``name``, numpy ``dtype`` code, and the count code for list properties."""

    name: str
    dtype: str
    list_count: str | None = None

    @property
    def type_name(self) -> str:
        """The PLY spelling, e.g. ``float`` or ``list uchar int``."""
        if self.list_count is None:
            return _TYPE_NAMES[self.dtype]
        return f"list {_TYPE_NAMES[self.list_count]} {_TYPE_NAMES[self.dtype]}"


@dataclass(frozen=True)
class PlyElementHeader:
    """One ``element`` line and its properties."""

    name: str
    count: int
    properties: tuple[PlyProperty, ...]
    line: int

    @property
    def has_lists(self) -> bool:
        """True when a row's size depends on its data."""
        return any(p.list_count is not None for p in self.properties)

    def min_row_bytes(self) -> int:
        """Bytes per binary row (a list counts only its length field, a lower bound)."""
        return sum(np.dtype(p.list_count or p.dtype).itemsize for p in self.properties)

    def dtype(self, byte_order: str) -> np.dtype:
        """Structured dtype of one binary row (scalar properties only)."""
        return np.dtype([(p.name, byte_order + p.dtype) for p in self.properties])


@dataclass(frozen=True)
class PlyHeader:
    """What a PLY header declares.

    Attributes:
        encoding: ``ascii``, ``binary_little_endian`` or ``binary_big_endian``.
        version: the format version string (``1.0``).
        elements: the elements in file order.
        comments: the text of every ``comment`` line.
        obj_info: the text of every ``obj_info`` line.
        body_offset: byte offset of the first body byte.
    """

    encoding: str
    version: str
    elements: tuple[PlyElementHeader, ...]
    comments: tuple[str, ...]
    obj_info: tuple[str, ...]
    body_offset: int

    @property
    def byte_order(self) -> str:
        """``<`` or ``>`` for binary files, ``=`` for ASCII."""
        return {"binary_little_endian": "<", "binary_big_endian": ">"}.get(self.encoding, "=")

    def element(self, name: str) -> PlyElementHeader | None:
        """The element called ``name``, or None."""
        return next((e for e in self.elements if e.name == name), None)

    def tags(self) -> dict[str, str]:
        """The ``comment animus3d KEY VALUE`` lines as ``{KEY: VALUE}``."""
        out = {}
        for text in self.comments:
            parts = text.split(None, 2)
            if len(parts) >= 2 and parts[0] == TAG:
                out[parts[1]] = parts[2] if len(parts) == 3 else ""
        return out


def _header_error(path: Path, lineno: int, text: str, message: str) -> FormatError:
    return FormatError(f"header line {lineno}: {message}", path=path, value=text)


def read_header(path: str | Path) -> PlyHeader:
    """Parse a PLY header without touching the body.

    Raises:
        FormatError: empty file, not a PLY, an unknown keyword or type, a bad count, or no
            ``end_header`` within :data:`MAX_HEADER_BYTES`; the message gives the line.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        head = fh.read(MAX_HEADER_BYTES)
    if not head:
        raise FormatError("the file is empty (0 bytes); a PLY file starts with a 'ply' line", path=path)
    encoding = version = None
    elements: list[PlyElementHeader] = []
    props: list[PlyProperty] = []
    comments: list[str] = []
    obj_info: list[str] = []
    pos, lineno = 0, 0

    def close_element() -> None:
        if elements and props is not None:
            last = elements[-1]
            elements[-1] = PlyElementHeader(last.name, last.count, tuple(props), last.line)

    while True:
        nl = head.find(b"\n", pos)
        if nl < 0:
            if len(head) >= MAX_HEADER_BYTES:
                raise FormatError(f"no 'end_header' line in the first {MAX_HEADER_BYTES} bytes", path=path)
            raw, nxt = head[pos:], len(head)
        else:
            raw, nxt = head[pos:nl], nl + 1
        lineno += 1
        try:
            text = raw.rstrip(b"\r").decode("ascii")
        except UnicodeDecodeError:
            raise _header_error(path, lineno, raw[:40], "not ASCII text; is this a PLY file?") from None
        words = text.split()
        if lineno == 1:
            if text.strip() != "ply":
                raise FormatError(f"not a PLY file: the first line is {text[:40]!r}, not 'ply'", path=path)
        elif not words:
            pass
        elif words[0] == "end_header":
            break
        elif words[0] == "format":
            if len(words) != 3 or words[1] not in ENCODINGS:
                raise _header_error(path, lineno, text, f"expected 'format <{'|'.join(ENCODINGS)}> 1.0'")
            encoding, version = words[1], words[2]
        elif words[0] == "comment":
            comments.append(text.split(None, 1)[1] if len(words) > 1 else "")
        elif words[0] == "obj_info":
            obj_info.append(text.split(None, 1)[1] if len(words) > 1 else "")
        elif words[0] == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise _header_error(path, lineno, text, "expected 'element <name> <count>' with a count ≥ 0")
            if any(e.name == words[1] for e in elements):
                raise _header_error(path, lineno, text, f"element {words[1]!r} declared twice")
            close_element()
            elements.append(PlyElementHeader(words[1], int(words[2]), (), lineno))
            props = []
        elif words[0] == "property":
            if not elements:
                raise _header_error(path, lineno, text, "a property line before any element line")
            prop = _parse_property(path, lineno, text, words)
            if any(p.name == prop.name for p in props):
                raise _header_error(path, lineno, text, f"property {prop.name!r} declared twice")
            props.append(prop)
        else:
            raise _header_error(path, lineno, text, f"unknown keyword {words[0]!r}")
        if nl < 0:
            raise FormatError("the header never ends: no 'end_header' line", path=path)
        pos = nxt
    close_element()
    if encoding is None:
        raise FormatError("the header has no 'format' line", path=path)
    return PlyHeader(encoding, version or "", tuple(elements), tuple(comments), tuple(obj_info), nxt)


def _parse_property(path: Path, lineno: int, text: str, words: list[str]) -> PlyProperty:
    if len(words) == 5 and words[1] == "list":
        for w in words[2:4]:
            if w not in PLY_TYPES:
                raise _header_error(path, lineno, text, f"unknown PLY type {w!r}")
        return PlyProperty(words[4], PLY_TYPES[words[3]], PLY_TYPES[words[2]])
    if len(words) != 3:
        raise _header_error(path, lineno, text, "expected 'property <type> <name>' or 'property list <t> <t> <name>'")
    if words[1] not in PLY_TYPES:
        raise _header_error(path, lineno, text, f"unknown PLY type {words[1]!r}; known: {', '.join(PLY_TYPES)}")
    return PlyProperty(words[2], PLY_TYPES[words[1]])


# --------------------------------------------------------------------------------------- layout
@dataclass(frozen=True)
class SplatLayout:
    """How a vertex element maps onto :class:`Splats`.

    Attributes:
        element: the vertex element.
        sh_degree: d, from the ``f_rest`` count.
        core: core property names in the canonical order ``x y z f_dc_0..2 f_rest_* opacity
            scale_0..2 rot_0..3``.
        extras: every other property name, in file order.
    """

    element: PlyElementHeader
    sh_degree: int
    core: tuple[str, ...]
    extras: tuple[str, ...]

    @property
    def sh_columns(self) -> list[str]:
        """Core names in ``sh[:, k, c]`` order (k-major): DC then channel-major ``f_rest``."""
        k_count = (self.sh_degree + 1) ** 2
        rest = k_count - 1
        return [f"f_dc_{c}" if k == 0 else f"f_rest_{c * rest + k - 1}" for k in range(k_count) for c in range(3)]


def _f_rest_names(k_minus_1: int) -> list[str]:
    return [f"f_rest_{j}" for j in range(3 * k_minus_1)]


def layout_errors(header: PlyHeader, path: Path) -> tuple[SplatLayout | None, list[FormatError]]:
    """Check the vertex element against the 3DGS layout; returns the layout and every error."""
    vertex = header.element(ELEMENT)
    if vertex is None:
        names = ", ".join(repr(e.name) for e in header.elements) or "none"
        return None, [FormatError(f"no element 'vertex' (elements: {names})", path=path)]
    errors: list[FormatError] = []
    names = [p.name for p in vertex.properties]
    missing = [n for n in REQUIRED if n not in names]
    if missing:
        errors.append(FormatError(f"missing required properties: {', '.join(missing)}", path=path, element=ELEMENT))
    rest = sorted((n for n in names if n.startswith("f_rest_")), key=lambda n: (len(n), n))
    degree = F_REST_DEGREE.get(len(rest))
    if degree is None:
        errors.append(FormatError(
            f"{len(rest)} f_rest properties: the count must be 3·((d+1)²−1) for SH degree d in 0..3, "
            "i.e. 0, 9, 24 or 45", path=path, element=ELEMENT, attribute="f_rest_*", value=len(rest)))
    else:
        want = _f_rest_names((degree + 1) ** 2 - 1)
        if rest != want:
            gap = next(w for w in want if w not in rest)
            errors.append(FormatError(f"f_rest properties are not numbered 0..{len(want) - 1}: {gap!r} is missing",
                                      path=path, element=ELEMENT, attribute=gap, value=len(rest)))
    for p in vertex.properties:
        if p.list_count is not None:
            errors.append(FormatError("list properties cannot describe a splat", path=path, element=ELEMENT,
                                      attribute=p.name, value=p.type_name))
        elif (p.name in REQUIRED or p.name in rest) and p.dtype not in ("f4", "f8"):
            errors.append(FormatError(f"type {p.type_name!r}: a core 3DGS property must be float or double",
                                      path=path, element=ELEMENT, attribute=p.name, value=p.type_name))
    if errors:
        return None, errors
    core = tuple([*REQUIRED[:6], *rest, *REQUIRED[6:]])
    extras = tuple(n for n in names if n not in core)
    return SplatLayout(vertex, degree, core, extras), []


def size_errors(header: PlyHeader, path: Path, file_size: int) -> list[FormatError]:
    """Check the declared row counts against the file length, before anything is allocated."""
    available = file_size - header.body_offset
    before = 0  # bytes (a lower bound when lists are involved) needed before the vertex rows
    for element in header.elements:
        if element.name == ELEMENT:
            break
        before += element.count * _min_row_bytes(element, header.encoding)
    vertex = header.element(ELEMENT)
    if vertex is None:
        return []
    row = _min_row_bytes(vertex, header.encoding)
    need = vertex.count * row
    held = available - before
    if need <= held:
        return []
    if header.encoding == "ascii":
        return [FormatError(
            f"the header declares {vertex.count} rows but the {max(held, 0)} bytes left in the file can hold at "
            f"most {max(held, 0) // max(row, 1)} ASCII rows of {len(vertex.properties)} values",
            path=path, element=ELEMENT, value=vertex.count)]
    held = max(held, 0)
    r, inside = divmod(held, row) if row else (0, 0)
    offset, prop = 0, vertex.properties[0].name if vertex.properties else None
    for p in vertex.properties:
        size = np.dtype(p.dtype).itemsize
        if inside < offset + size:
            prop = p.name
            break
        offset += size
    return [FormatError(
        f"truncated: the data ends in this row; the header declares {vertex.count} rows of {row} bytes "
        f"({need} bytes) but only {held} bytes of vertex data follow the header",
        path=path, element=ELEMENT, index=int(r), attribute=prop)]


def _min_row_bytes(element: PlyElementHeader, encoding: str) -> int:
    if encoding == "ascii":  # each value needs at least one character and one separator
        return 2 * len(element.properties)
    return element.min_row_bytes()


# -------------------------------------------------------------------------------------- decoding
def _as_slice(cols: list[int]) -> slice | np.ndarray:
    """Consecutive columns as a slice (a view, no copy), others as an index array."""
    if cols == list(range(cols[0], cols[0] + len(cols))):
        return slice(cols[0], cols[0] + len(cols))
    return np.array(cols)


class _Decoder:
    """Turns chunks of raw vertex rows into activated splat arrays, checking every value."""

    def __init__(self, layout: SplatLayout, row_dtype: np.dtype, n: int, path: Path, collect: bool) -> None:
        self.layout, self.path, self.collect = layout, path, collect
        bases = {row_dtype.fields[name][0].str[1:] for name in row_dtype.names}
        self.uniform = len(bases) == 1
        if self.uniform:
            self.base = np.dtype(row_dtype.fields[row_dtype.names[0]][0])
            order = list(row_dtype.names)
        else:
            order = list(layout.core)
        self.width = len(order)
        col = {name: i for i, name in enumerate(order)}
        self.core_cols = np.array([col[c] for c in layout.core])
        self.mean_cols = np.array([col[c] for c in ("x", "y", "z")])
        self.sh_cols = np.array([col[c] for c in layout.sh_columns])
        self.op_col = col["opacity"]
        self.scale_cols = _as_slice([col[f"scale_{i}"] for i in range(3)])
        self.rot_cols = _as_slice([col[f"rot_{i}"] for i in range(4)])
        self.rows = max(256, _CHUNK_BYTES // max(row_dtype.itemsize, 1))
        k = (layout.sh_degree + 1) ** 2
        self.means = np.empty((n, 3), np.float32)
        self.sh = np.empty((n, k, 3), np.float32)
        self.opacities = np.empty(n, np.float32)
        self.scales = np.empty((n, 3), np.float32)
        self.quats = np.empty((n, 4), np.float32)
        self.extras = {name: np.empty(n, row_dtype.fields[name][0].newbyteorder("=")) for name in layout.extras}
        self.findings: dict[tuple[str, str], list[Any]] = {}
        self._flat: dict[int, np.ndarray] = {}

    def _gather(self, block: np.ndarray, key: str, cols: np.ndarray, out: np.ndarray) -> None:
        """``out[r, j] = block[r, cols[j]]`` as one flat take (fast for any column order)."""
        if cols.size and np.array_equal(cols, np.arange(cols[0], cols[0] + cols.size)):
            out.reshape(block.shape[0], -1)[...] = block[:, cols[0]:cols[0] + cols.size]
            return
        if key not in self._flat:
            self._flat[key] = (np.arange(self.rows)[:, None] * self.width + cols[None, :]).ravel()
        idx = self._flat[key][: block.shape[0] * len(cols)]
        if block.dtype == out.dtype and out.flags.c_contiguous:
            np.take(block.reshape(-1), idx, out=out.reshape(-1), mode="clip")
        else:
            out[...] = np.take(block.reshape(-1), idx, mode="clip").reshape(out.shape)

    def feed(self, start: int, chunk: np.ndarray) -> None:
        """Decode rows ``start .. start+len(chunk)`` given as a structured array."""
        n = len(chunk)
        stop = start + n
        if self.uniform:
            block = chunk.view(self.base).reshape(n, self.width)
            if not block.dtype.isnative:
                block = block.astype(block.dtype.newbyteorder("="))
        else:
            block = np.empty((n, self.width), np.float64)
            for j, name in enumerate(self.layout.core):
                block[:, j] = chunk[name]
        if not np.isfinite(block.sum()):
            self._nonfinite(block, start)
        self._gather(block, "means", self.mean_cols, self.means[start:stop])
        self._gather(block, "sh", self.sh_cols, self.sh[start:stop])
        self.opacities[start:stop] = sigmoid(block[:, self.op_col])
        with np.errstate(over="ignore"):  # an overflow is reported just below, with its row
            scales = exp_scale(block[:, self.scale_cols])
        if not np.isfinite(scales.sum()):
            self._overflow(block, scales, start)
        self.scales[start:stop] = scales
        raw_q = block[:, self.rot_cols]
        quats, bad = normalize_quats(raw_q)
        if bad.any():
            self._zero_quats(raw_q, bad, start)
        self.quats[start:stop] = quats
        for name, out in self.extras.items():
            out[start:stop] = chunk[name]

    def _report(self, kind: str, name: str, row: int, value: Any, message: str, count: int) -> None:
        if not self.collect:
            raise FormatError(message, path=self.path, element=ELEMENT, index=row, attribute=name, value=value)
        entry = self.findings.setdefault((kind, name), [row, value, message, 0])
        entry[3] += count

    def _nonfinite(self, block: np.ndarray, start: int) -> None:
        bad = ~np.isfinite(block[:, self.core_cols])
        for j in np.flatnonzero(bad.any(axis=0)):
            rows = np.flatnonzero(bad[:, j])
            value = float(block[rows[0], self.core_cols[j]])
            self._report("nonfinite", self.layout.core[j], start + int(rows[0]), value,
                         "not finite: NaN and Inf raw values are reported, never dropped", len(rows))

    def _overflow(self, block: np.ndarray, scales: np.ndarray, start: int) -> None:
        raw = block[:, self.scale_cols]
        bad = ~np.isfinite(scales) & np.isfinite(raw)
        for j in np.flatnonzero(bad.any(axis=0)):
            rows = np.flatnonzero(bad[:, j])
            self._report("overflow", f"scale_{j}", start + int(rows[0]), float(raw[rows[0], j]),
                         "σ = exp(raw) overflows float32 (a raw log-scale must be below 88.7)", len(rows))

    def _zero_quats(self, raw_q: np.ndarray, bad: np.ndarray, start: int) -> None:
        zero = np.flatnonzero(bad & (raw_q == 0).all(axis=1))
        if len(zero):
            self._report("zero", "rot_0..rot_3", start + int(zero[0]), [0.0, 0.0, 0.0, 0.0],
                         "zero quaternion: no rotation can be recovered from it", len(zero))

    def splats(self) -> Splats:
        """The decoded splats (call after every row was fed)."""
        return Splats(self.means, self.quats, self.scales, self.opacities, self.sh, self.extras)

    def problems(self) -> list[Problem]:
        """The collected findings as :class:`Problem` (``collect=True`` only)."""
        return [Problem(f"{ELEMENT}.{name}", row, value, message, count=count)
                for (_, name), (row, value, message, count) in self.findings.items()]


def _decode(path: Path, header: PlyHeader, layout: SplatLayout, collect: bool) -> _Decoder:
    vertex = layout.element
    if header.encoding != "ascii" and header.elements[0].name == ELEMENT:
        row_dtype = vertex.dtype(header.byte_order)
        decoder = _Decoder(layout, row_dtype, vertex.count, path, collect)
        rows = decoder.rows
        buf = np.empty(rows * row_dtype.itemsize, np.uint8)
        view = memoryview(buf)
        with open(path, "rb") as fh:
            fh.seek(header.body_offset)
            for start in range(0, vertex.count, rows):
                n = min(rows, vertex.count - start)
                size = n * row_dtype.itemsize
                got = fh.readinto(view[:size])
                if got != size:  # the file shrank after the size check
                    raise FormatError("truncated while reading", path=path, element=ELEMENT, index=start + got //
                                      row_dtype.itemsize)
                decoder.feed(start, buf[:size].view(row_dtype))
        return decoder
    data = _plyfile_vertices(path)
    decoder = _Decoder(layout, data.dtype, len(data), path, collect)
    for start in range(0, len(data), decoder.rows):
        decoder.feed(start, data[start:start + decoder.rows])
    return decoder


def _plyfile_vertices(path: Path) -> np.ndarray:
    """The vertex rows parsed by plyfile (ASCII, or binary files with list elements first)."""
    from plyfile import PlyData, PlyElementParseError, PlyHeaderParseError

    try:
        data = PlyData.read(str(path))[ELEMENT].data  # a path: plyfile closes its own text wrapper
    except PlyElementParseError as exc:
        raise FormatError(exc.message, path=path, element=exc.element.name if exc.element else None,
                          index=exc.row, attribute=exc.prop.name if exc.prop else None) from None
    except PlyHeaderParseError as exc:
        raise FormatError(f"header: {exc.message}", path=path, value=exc.line) from None
    return np.ascontiguousarray(data)


def _ignored(header: PlyHeader, path: Path) -> list[FormatError]:
    """Notes on what a read leaves out: non-vertex elements, and bytes after the last row."""
    notes = [FormatError(f"element with {e.count} rows is not splat data and is not read", path=path, element=e.name)
             for e in header.elements if e.name != ELEMENT]
    if header.encoding != "ascii" and not any(e.has_lists for e in header.elements):
        extra = path.stat().st_size - header.body_offset - sum(e.count * e.min_row_bytes() for e in header.elements)
        if extra > 0:
            notes.append(FormatError(f"{extra} bytes follow the last row declared by the header and are not read",
                                     path=path))
    return notes


def _checked_layout(path: Path) -> tuple[PlyHeader, SplatLayout]:
    header = read_header(path)
    layout, errors = layout_errors(header, path)
    if errors:
        raise errors[0]
    errors = size_errors(header, path, path.stat().st_size)
    if errors:
        raise errors[0]
    return header, layout


# ----------------------------------------------------------------------------------------- read
def read_splats(path: str | Path) -> tuple[Splats, PlyHeader]:
    """The splats of a 3DGS PLY and its header.

    Raises:
        FormatError: located: file, element ``vertex``, row, property and value.
    """
    path = Path(path)
    header, layout = _checked_layout(path)
    splats = _decode(path, header, layout, collect=False).splats()
    for note in _ignored(header, path):
        warnings.warn(str(note), stacklevel=3)
    filler = [n for n in header.tags().get("filler", "").split() if n in NORMALS and n in splats.extras]
    filler = [n for n in filler if not np.any(splats.extras[n])]  # the zeros our writer put there: not data
    if filler:
        splats = splats.replace(extras={k: v for k, v in splats.extras.items() if k not in filler})
    return splats, header


def read(path: str | Path, *, frame: CoordinateFrame | str | None = None) -> SplatAsset:
    """Read a 3DGS PLY file as a static :class:`SplatAsset`.

    Args:
        path: the ``.ply`` file.
        frame: the coordinate frame of the data; by default the frame our writer recorded in a
            ``comment animus3d frame XYZ`` line, else ``RDF`` (COLMAP), since PLY records none.

    Returns:
        The asset; ``metadata.provenance`` holds ``source``, ``format`` and ``encoding``.

    Raises:
        FormatError: the file is not a readable 3DGS PLY; the message locates the problem.
    """
    path = Path(path)
    splats, header = read_splats(path)
    tags = header.tags()
    return SplatAsset(splats, None, _metadata(path, header, tags, frame))


def _metadata(path: Path, header: PlyHeader, tags: dict[str, str], frame: Any) -> Metadata:
    def bad(key: str, message: str) -> FormatError:
        return FormatError(f"comment '{TAG} {key}': {message}", path=path, value=tags[key])

    try:
        frame = as_frame(frame if frame is not None else tags.get("frame", "RDF"))
    except ValueError as exc:
        raise bad("frame", str(exc)) from None
    color_space = tags.get("color_space", "srgb_rec709_display")
    if color_space not in COLOR_SPACES:
        raise bad("color_space", f"must be one of {list(COLOR_SPACES)}")
    try:
        mpu = float(tags.get("meters_per_unit", "1.0"))
    except ValueError as exc:
        raise bad("meters_per_unit", str(exc)) from None
    try:
        name = json.loads(tags["name"]) if "name" in tags else path.stem
    except ValueError as exc:
        raise bad("name", f"not a JSON string ({exc})") from None
    provenance: dict[str, Any] = {"source": str(path), "format": "ply", "encoding": header.encoding}
    foreign = [c for c in header.comments if not c.startswith(TAG + " ")]
    if foreign:
        provenance["comments"] = foreign
    if header.obj_info:
        provenance["obj_info"] = list(header.obj_info)
    return Metadata(name=str(name), frame=frame, meters_per_unit=mpu, color_space=color_space,
                    provenance=provenance)


# ---------------------------------------------------------------------------------------- write
def _extra_columns(name: str, values: np.ndarray, n: int) -> list[tuple[str, np.ndarray]]:
    """An extra as PLY columns: ``[N]`` stays, ``[N, M]`` becomes ``name_0 .. name_{M-1}``."""
    a = np.asarray(values)
    if a.ndim == 0 or a.shape[0] != n or a.ndim > 2:
        raise FormatError(f"shape {list(a.shape)}: an extra must be [N] or [N, M] with N={n}",
                          attribute=f"extras[{name!r}]")
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    elif a.dtype == np.float16:
        a = a.astype(np.float32)
    elif a.dtype.kind in "iu" and a.dtype.itemsize == 8:
        small = np.dtype(a.dtype.kind + "4")
        info = np.iinfo(small)
        if a.size and (a.min() < info.min or a.max() > info.max):
            i = int(np.flatnonzero((a.reshape(n, -1) < info.min).any(1) | (a.reshape(n, -1) > info.max).any(1))[0])
            raise FormatError(f"does not fit a PLY {_TYPE_NAMES[small.str[1:]]} (PLY has no 64-bit integers)",
                              attribute=f"extras[{name!r}]", index=i, value=a[i].tolist())
        a = a.astype(small)
    if a.dtype.newbyteorder("<").str[1:] not in _TYPE_NAMES:
        raise FormatError(f"dtype {a.dtype}: PLY has no such type", attribute=f"extras[{name!r}]")
    if a.ndim == 1:
        return [(name, a)]
    return [(f"{name}_{j}", a[:, j]) for j in range(a.shape[1])]


def _columns(splats: Splats) -> tuple[list[tuple[str, str]], dict[str, np.ndarray], list[str]]:
    """The written properties ``[(name, '<f4' …)]``, the extra columns, and the normals written as zeros."""
    n, degree = splats.count, splats.sh_degree
    extras = dict(splats.extras)
    columns: dict[str, np.ndarray] = {}
    filler = [k for k in NORMALS if not (k in extras and np.asarray(extras[k]).ndim == 1)]
    for k in NORMALS:
        if k not in filler:
            columns.update(_extra_columns(k, extras.pop(k), n))
    extra_cols: dict[str, np.ndarray] = {}
    for key, values in extras.items():
        for name, col in _extra_columns(key, values, n):
            extra_cols[name] = col
    rest = _f_rest_names((degree + 1) ** 2 - 1)
    core = ["x", "y", "z"] + list(NORMALS) + ["f_dc_0", "f_dc_1", "f_dc_2"] + rest + list(REQUIRED[6:])
    for name in extra_cols:
        if name in core or not name or any(ch.isspace() for ch in name) or not name.isascii():
            raise FormatError("clashes with a core 3DGS property or is not a valid PLY property name "
                              "(ASCII, no spaces)", attribute=f"extras[{name!r}]")
    fields = [(c, "<" + (columns[c].dtype.str[1:] if c in columns else "f4")) for c in core]
    fields += [(c, "<" + a.dtype.str[1:]) for c, a in extra_cols.items()]
    columns.update(extra_cols)
    return fields, columns, filler


def _header_bytes(fields: list[tuple[str, str]], n: int, metadata: Metadata, encoding: str,
                  filler: list[str]) -> bytes:
    lines = ["ply", f"format {encoding} 1.0",
             f"comment {TAG} frame {metadata.frame.code}",
             f"comment {TAG} color_space {metadata.color_space}",
             f"comment {TAG} meters_per_unit {float(metadata.meters_per_unit)!r}"]
    if metadata.name:
        lines.append(f"comment {TAG} name {json.dumps(metadata.name, ensure_ascii=True)}")
    if filler:
        lines.append(f"comment {TAG} filler {' '.join(filler)}")
    lines.append(f"element {ELEMENT} {n}")
    lines += [f"property {_TYPE_NAMES[code[1:]]} {name}" for name, code in fields]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def _write_rows(fh: BinaryIO, rows: np.ndarray) -> None:
    """Append one chunk of encoded rows (kept separate so tests can make a write fail midway)."""
    fh.write(memoryview(np.ascontiguousarray(rows)).cast("B"))


class _Encoder:
    """Fills chunks of rows in the written layout from activated splat arrays."""

    def __init__(self, splats: Splats, fields: list[tuple[str, str]], columns: dict[str, np.ndarray]) -> None:
        self.s, self.fields, self.columns = splats, fields, columns
        self.dtype = np.dtype(fields)
        self.uniform = all(code == "<f4" for _, code in fields)
        self.width = len(fields)
        k = (splats.sh_degree + 1) ** 2
        # position of file column (dc_c, then f_rest channel-major) inside a flattened sh row [k*3]
        self.sh_src = np.array([c for c in range(3)] + [kk * 3 + c for c in range(3) for kk in range(1, k)])
        self.rows = max(256, _CHUNK_BYTES // self.dtype.itemsize)
        self.flat = (np.arange(self.rows)[:, None] * (3 * k) + self.sh_src[None, :]).ravel()
        self.sh_tmp = np.empty((self.rows, self.sh_src.size), np.float32)

    def core_block(self, i: int, j: int, out: np.ndarray) -> None:
        """Write the core columns of rows i..j into ``out[:, :14+3(K-1)]`` (float32 ``[n, C]``)."""
        s, n = self.s, j - i
        k3 = self.sh_src.size
        out[:, 0:3] = s.means[i:j]
        for c, name in enumerate(NORMALS):
            out[:, 3 + c] = self.columns[name][i:j] if name in self.columns else 0.0
        tmp = self.sh_tmp[:n]
        np.take(s.sh[i:j].reshape(-1), self.flat[: n * k3], out=tmp.reshape(-1), mode="clip")
        out[:, 6:6 + k3] = tmp
        out[:, 6 + k3] = logit(s.opacities[i:j])
        out[:, 7 + k3:10 + k3] = log_scale(s.scales[i:j])
        out[:, 10 + k3:14 + k3] = s.quats[i:j]

    def chunks(self) -> Any:
        """Yield ``[n]`` structured (or ``[n, C]`` float32) chunks of encoded rows."""
        n_core = 14 + self.sh_src.size
        if self.uniform:
            buf = np.empty((self.rows, self.width), "<f4")
        else:
            buf = np.empty(self.rows, self.dtype)
            core = np.empty((self.rows, n_core), "<f4")
        for i in range(0, self.s.count, self.rows):
            j = min(i + self.rows, self.s.count)
            if self.uniform:
                out = buf[: j - i]
                self.core_block(i, j, out)
                for c, (name, _) in enumerate(self.fields[n_core:], start=n_core):
                    out[:, c] = self.columns[name][i:j]
            else:
                out, blk = buf[: j - i], core[: j - i]
                self.core_block(i, j, blk)
                for c, (name, _) in enumerate(self.fields):
                    out[name] = blk[:, c] if c < n_core and name not in self.columns else self.columns[name][i:j]
            yield out


def write_splats(splats: Splats, path: str | Path, metadata: Metadata | None = None, *, ascii: bool = False) -> None:
    """Write splats to ``path`` directly (not atomic: :func:`write` stages it).

    Args:
        splats: the splats; their extras follow the core properties with their dtype (bool → uchar,
            float16 → float, int64 → int when it fits; ``[N, M]`` extras become ``name_0 …``).
        path: the output file.
        metadata: recorded in ``comment animus3d …`` lines (frame, colour space, units, name).
        ascii: write ``format ascii 1.0`` instead of binary little-endian.
    """
    metadata = metadata or Metadata()
    fields, columns, filler = _columns(splats)
    encoding = "ascii" if ascii else "binary_little_endian"
    head = _header_bytes(fields, splats.count, metadata, encoding, filler)
    encoder = _Encoder(splats, fields, columns)
    with open(path, "wb") as fh:
        fh.write(head)
        for chunk in encoder.chunks():
            if ascii:
                _write_text_rows(fh, chunk, fields)
            else:
                _write_rows(fh, chunk)


def _write_text_rows(fh: BinaryIO, chunk: np.ndarray, fields: list[tuple[str, str]]) -> None:
    """ASCII rows: float32 with 9 significant digits and double with 17 (both round-trip exactly)."""
    fmt = {"f4": "%.9g", "f8": "%.17g"}
    formats = [fmt.get(code[1:], "%d") for _, code in fields]
    table = chunk if chunk.dtype.names is None else [chunk[name] for name, _ in fields]
    cols = table.T if isinstance(table, np.ndarray) else table
    lines = [" ".join(f % v for f, v in zip(formats, row)) for row in zip(*[c.tolist() for c in cols])]
    fh.write(("\n".join(lines) + "\n").encode("ascii") if lines else b"")


def write(asset: SplatAsset, path: Path, stage: Stage, *, ascii: bool = False) -> None:
    """Write an asset's canonical splats as one PLY (the registry's writer entry point).

    An animated asset's motion cannot live in one PLY: it is left out with a warning that
    names the ``ply-sequence`` format, which keeps it.
    """
    if asset.motion is not None:
        warnings.warn(f"{path}: a single PLY holds only the canonical splats; the motion "
                      f"({asset.motion.kind}) is not written. Save to a folder (format 'ply-sequence') "
                      "to keep it.", stacklevel=3)
    write_splats(asset.splats, stage.reserve(path), asset.metadata, ascii=ascii)


# ------------------------------------------------------------------------------ validate / describe
def _problem(error: FormatError, default: str, severity: str = "error") -> Problem:
    where = error.element or default
    if error.attribute is not None:
        where = f"{where}.{error.attribute}"
    return Problem(where, error.index, error.value, error.reason, severity=severity)


def validate_file(path: str | Path) -> list[Problem]:
    """Every format-level problem of a PLY file, as :class:`Problem` (nothing is raised).

    Reports header errors, missing or non-float core properties, an impossible ``f_rest`` count,
    a body shorter than the header declares, and then (when the body can be read) every property
    with NaN/Inf values, σ overflow and zero quaternions, each with its first row and a count.
    Unread elements and trailing bytes are reported as warnings.
    """
    path = Path(path)
    try:
        header = read_header(path)
    except FormatError as exc:
        return [_problem(exc, "ply.header")]
    layout, errors = layout_errors(header, path)
    errors += size_errors(header, path, path.stat().st_size)
    if errors or layout is None:
        return [_problem(e, "ply.header") for e in errors]
    notes = [_problem(w, "ply", "warning") for w in _ignored(header, path)]
    try:
        return _decode(path, header, layout, collect=True).problems() + notes
    except FormatError as exc:
        return [_problem(exc, "ply.body")] + notes


def _summarise(props: tuple[PlyProperty, ...]) -> str:
    """``x y z f_dc_0..2 f_rest_0..44 …`` with runs collapsed, plus the types."""
    words: list[str] = []
    i = 0
    while i < len(props):
        stem, _, num = props[i].name.rpartition("_")
        j = i
        if stem and num.isdigit():
            while (j + 1 < len(props) and props[j + 1].name == f"{stem}_{int(num) + j + 1 - i}"
                   and props[j + 1].dtype == props[i].dtype):
                j += 1
        words.append(props[i].name if j == i else f"{props[i].name}..{props[j].name.rpartition('_')[2]}")
        i = j + 1
    types = sorted({p.type_name for p in props})
    return " ".join(words) + f" ({len(props)} × {'/'.join(types)})"


def describe(path: str | Path) -> dict[str, str]:
    """Lines for ``animus3d info``: encoding, elements, vertex properties, SH degree, comments."""
    path = Path(path)
    header = read_header(path)
    out = {"ply encoding": f"{header.encoding} {header.version}",
           "ply elements": ", ".join(f"{e.name} × {e.count}" for e in header.elements) or "none"}
    vertex = header.element(ELEMENT)
    if vertex is not None:
        out["ply properties"] = _summarise(vertex.properties)
        layout, _ = layout_errors(header, path)
        if layout is not None:
            out["ply sh degree"] = str(layout.sh_degree)
            filler = header.tags().get("filler", "").split()
            out["ply extras"] = " ".join(e for e in layout.extras if e not in filler) or "none"
            if filler:
                out["ply zero-filled"] = " ".join(filler)
    if header.comments:
        out["ply comments"] = " | ".join(header.comments)
    return out
