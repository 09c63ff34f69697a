"""INRIA 3DGS PLY files: read any 3DGS PLY, write the reference layout.

Reading accepts ``binary_little_endian``, ``binary_big_endian`` and ``ascii`` files with the
properties in any order, SH degree 0–3 (inferred from the ``f_rest_*`` count, channel-major) and
any extra per-vertex properties, which land in :attr:`Splats.extras` with their dtype. Stored
values are raw (``log σ``, ``logit α``, unnormalised w,x,y,z quaternions) and are activated in
float64 by :mod:`animus3d_io.activations`.

Writing produces ``x y z nx ny nz f_dc_0..2 f_rest_* opacity scale_0..2 rot_0..3`` (float32,
binary little-endian unless ``ascii=True``) followed by the extras, plus ``comment animus3d …``
header lines that record the coordinate frame, colour space, units and name (other readers skip
comments). :func:`write` puts the data in ``RDF`` (COLMAP), the frame every 3DGS tool assumes of a
PLY, unless ``frame="asset"`` (:func:`in_ply_frame`). See ``docs/formats/ply.md``.

Before any body is read the header is parsed and the declared row count is checked against the
file's length (:mod:`animus3d_io.formats.ply_header`), so a corrupt count can never trigger a huge
allocation; the rows are then decoded and encoded in cache-sized chunks
(:mod:`animus3d_io.formats.ply_rows`).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from ..asset import COLOR_SPACES, Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..json_text import loads as json_loads
from ..splats import Splats
from ..transforms import convert_frame
from .hashing import source_record_later
from .ply_header import (
    ELEMENT,
    ENCODINGS,
    F_REST_DEGREE,
    MAX_HEADER_BYTES,
    NORMALS,
    PLY_TYPES,
    REQUIRED,
    TAG,
    TYPE_NAMES,
    PlyElementHeader,
    PlyHeader,
    PlyProperty,
    SplatLayout,
    checked_layout,
    f_rest_names,
    layout_errors,
    read_header,
    size_errors,
    unread_notes,
)
from .ply_options import PlyReadOptions, PlyWriteOptions
from .ply_packed import describe as describe_packed
from .ply_packed import is_packed
from .ply_packed import notes as packed_notes
from .ply_packed import read_splats as read_packed
from .ply_packed import validate_file as validate_packed
from .ply_rows import Encoder, decode

__all__ = [
    "ELEMENT", "ENCODINGS", "F_REST_DEGREE", "MAX_HEADER_BYTES", "NORMALS", "PLY_TYPES", "REQUIRED", "TAG",
    "PLY_FRAME", "PlyElementHeader", "PlyHeader", "PlyProperty", "SplatLayout", "describe", "in_ply_frame",
    "layout_errors", "read", "read_header", "read_splats", "size_errors", "tag_comments", "validate_file", "write",
    "write_splats",
]  # fmt: skip

PLY_FRAME = "RDF"
"""The frame :func:`write` puts the data in by default: x right, y down, z forward (COLMAP/OpenCV), the
frame of every 3DGS trainer's output and the one SuperSplat, Spark and splat-transform assume of a PLY."""


# ----------------------------------------------------------------------------------------- read
def read_splats(path: str | Path) -> tuple[Splats, PlyHeader]:
    """The splats of a 3DGS PLY and its header.

    ``opacity`` logits of ``+inf`` and ``-inf`` (splat-transform writes ``+inf`` when an opacity
    rounds to 1) are read as opacity 1 and 0, with one ``UserWarning`` per file that names the
    file, the property, the rows of each sign and the first of them. Every other non-finite raw
    value (a NaN opacity, an infinite position, scale, rotation or SH coefficient) is an error.
    The PLY sequence reader reads every frame through this function, so it behaves the same.

    A PlayCanvas compressed PLY (``packed_*`` vertex properties) is decoded by
    :mod:`animus3d_io.formats.ply_packed`; what it leaves unread is said in the same kind of warning.

    Raises:
        FormatError: located: file, element ``vertex``, row, property and value.
    """
    path = Path(path)
    header = read_header(path)
    if is_packed(header):
        packed = read_packed(path, header)
        for note in packed_notes(header, path):
            warnings.warn(str(note), UserWarning, stacklevel=3)
        return packed, header
    header, layout = checked_layout(path, header)
    decoder = decode(path, header, layout, collect=False)
    splats = decoder.splats()
    for note in decoder.notes() + unread_notes(header, path):
        warnings.warn(str(note), UserWarning, stacklevel=3)
    filler = [n for n in header.tags().get("filler", "").split() if n in NORMALS and n in splats.extras]
    filler = [n for n in filler if not np.any(splats.extras[n])]  # the zeros our writer put there: not data
    if filler:
        splats = splats.replace(extras={k: v for k, v in splats.extras.items() if k not in filler})
    return splats, header


def read(path: str | Path, *, assume_frame: CoordinateFrame | str | None = None) -> SplatAsset:
    """Read a 3DGS PLY file as a static :class:`SplatAsset`.

    Args:
        path: the ``.ply`` file.
        assume_frame: the coordinate frame the data is in (a label: no value moves); by default the
            frame our writer recorded in a ``comment animus3d frame XYZ`` line, else ``RDF`` (COLMAP),
            since PLY records none.

    Returns:
        The asset; ``metadata.provenance`` holds ``source``, ``format`` and ``encoding``.

    Raises:
        OptionError: ``assume_frame`` is not a coordinate frame code.
        FormatError: the file is not a readable 3DGS PLY; the message locates the problem.
    """
    path = Path(path)
    opts = PlyReadOptions.parse({"assume_frame": assume_frame}, path=path)
    record = source_record_later(path)  # the file's SHA-256, hashed in a thread while the rows are decoded
    splats, header = read_splats(path)
    tags = header.tags()
    return SplatAsset(splats, None, _metadata(path, header, tags, opts.assume_frame, record.result()))


def _metadata(path: Path, header: PlyHeader, tags: dict[str, str], frame: Any, record: dict[str, str]) -> Metadata:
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
    if not (np.isfinite(mpu) and mpu > 0):
        raise bad("meters_per_unit", "must be a positive, finite number")
    stem = path.stem
    if is_packed(header) and path.name.lower().endswith(".compressed.ply"):
        stem = path.name[: -len(".compressed.ply")]
    name = json_loads(tags["name"], path=path, what=f"comment '{TAG} name'") if "name" in tags else stem
    if not isinstance(name, str):
        raise bad("name", f"must be a JSON string, not {type(name).__name__}")
    kind = "ply-compressed" if is_packed(header) else "ply"
    provenance: dict[str, Any] = {**record, "format": kind, "encoding": header.encoding}
    foreign = [c for c in header.comments if not c.startswith(TAG + " ")]
    if foreign:
        provenance["comments"] = foreign
    if header.obj_info:
        provenance["obj_info"] = list(header.obj_info)
    return Metadata(name=str(name), frame=frame, meters_per_unit=mpu, color_space=color_space, provenance=provenance)


# ---------------------------------------------------------------------------------------- write
def in_ply_frame(asset: SplatAsset, frame: str = PLY_FRAME) -> SplatAsset:
    """The asset in the frame a PLY of it is written in (a pure function).

    Args:
        asset: the asset, in any frame.
        frame: ``"RDF"`` (:data:`PLY_FRAME`): positions, quaternions and SH (every degree, exactly) of
            the canonical splats and of a baked motion are rotated with
            :func:`~animus3d_io.transforms.convert_frame`, and ``nx ny nz`` extras, when all three
            are there, are rotated with them (they are normals); ``"asset"``: the asset unchanged.

    Returns:
        The asset whose ``metadata.frame`` is the frame to record in the file.
    """
    if frame == "asset" or asset.metadata.frame.code == PLY_FRAME:
        return asset
    if frame != PLY_FRAME:
        raise ValueError(f"frame {frame!r}: must be {PLY_FRAME!r} or 'asset'")
    rotation = asset.metadata.frame.matrix_to(PLY_FRAME)
    out = convert_frame(asset, PLY_FRAME)
    return out.replace(splats=_rotated_normals(out.splats, rotation))


def _rotated_normals(splats: Splats, rotation: np.ndarray) -> Splats:
    """``nx ny nz`` extras (all three, [N] floats) turned by ``rotation`` [3, 3]: a frame change turns normals too."""
    names = list(NORMALS)
    columns = [np.asarray(splats.extras.get(k)) for k in names]
    if any(k not in splats.extras for k in names) or any(c.ndim != 1 or c.dtype.kind != "f" for c in columns):
        return splats
    turned = np.stack(columns, axis=1).astype(np.float64) @ np.asarray(rotation, np.float64).T
    extras = dict(splats.extras)
    extras.update({k: turned[:, i].astype(columns[i].dtype) for i, k in enumerate(names)})
    return splats.replace(extras=extras)


def _extra_columns(name: str, values: np.ndarray, n: int) -> list[tuple[str, np.ndarray]]:
    """An extra as PLY columns: ``[N]`` stays, ``[N, M]`` becomes ``name_0 .. name_{M-1}``."""
    a = np.asarray(values)
    if a.ndim == 0 or a.shape[0] != n or a.ndim > 2:
        raise FormatError(
            f"shape {list(a.shape)}: an extra must be [N] or [N, M] with N={n}", attribute=f"extras[{name!r}]"
        )
    if a.dtype == np.bool_:
        a = a.astype(np.uint8)
    elif a.dtype == np.float16:
        a = a.astype(np.float32)
    elif a.dtype.kind in "iu" and a.dtype.itemsize == 8:
        small = np.dtype(a.dtype.kind + "4")
        info = np.iinfo(small)
        if a.size and (a.min() < info.min or a.max() > info.max):
            i = int(np.flatnonzero((a.reshape(n, -1) < info.min).any(1) | (a.reshape(n, -1) > info.max).any(1))[0])
            raise FormatError(
                f"does not fit a PLY {TYPE_NAMES[small.str[1:]]} (PLY has no 64-bit integers)",
                attribute=f"extras[{name!r}]",
                index=i,
                value=a[i].tolist(),
            )
        a = a.astype(small)
    if a.dtype.newbyteorder("<").str[1:] not in TYPE_NAMES:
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
    rest = f_rest_names((degree + 1) ** 2 - 1)
    core = ["x", "y", "z"] + list(NORMALS) + ["f_dc_0", "f_dc_1", "f_dc_2"] + rest + list(REQUIRED[6:])
    for name in extra_cols:
        if name in core or not name or any(ch.isspace() for ch in name) or not name.isascii():
            raise FormatError(
                "clashes with a core 3DGS property or is not a valid PLY property name (ASCII, no spaces)",
                attribute=f"extras[{name!r}]",
            )
    fields = [(c, "<" + (columns[c].dtype.str[1:] if c in columns else "f4")) for c in core]
    fields += [(c, "<" + a.dtype.str[1:]) for c, a in extra_cols.items()]
    columns.update(extra_cols)
    return fields, columns, filler


def tag_comments(metadata: Metadata) -> list[str]:
    """The ``comment animus3d …`` header lines that record ``metadata`` (frame, colour space, units, name)."""
    lines = [
        f"comment {TAG} frame {metadata.frame.code}",
        f"comment {TAG} color_space {metadata.color_space}",
        f"comment {TAG} meters_per_unit {float(metadata.meters_per_unit)!r}",
    ]
    if metadata.name:
        lines.append(f"comment {TAG} name {json.dumps(metadata.name, ensure_ascii=True)}")
    return lines


def _header_bytes(fields: list[tuple[str, str]], n: int, metadata: Metadata, encoding: str, filler: list[str]) -> bytes:
    lines = ["ply", f"format {encoding} 1.0", *tag_comments(metadata)]
    if filler:
        lines.append(f"comment {TAG} filler {' '.join(filler)}")
    lines.append(f"element {ELEMENT} {n}")
    lines += [f"property {TYPE_NAMES[code[1:]]} {name}" for name, code in fields]
    lines.append("end_header")
    return ("\n".join(lines) + "\n").encode("ascii")


def _write_rows(fh: BinaryIO, rows: np.ndarray) -> None:
    """Append one chunk of encoded rows (kept separate so tests can make a write fail midway)."""
    fh.write(np.ascontiguousarray(rows).data.cast("B"))


def write_splats(splats: Splats, path: str | Path, metadata: Metadata | None = None, *, ascii: bool = False) -> None:
    """Write splats to ``path`` directly (not atomic: :func:`write` stages it).

    The splats are written as they are, in the frame ``metadata.frame`` names (default RDF), with no
    frame change: :func:`write` converts an asset to RDF first (:func:`in_ply_frame`).

    Args:
        splats: the splats; their extras follow the core properties with their dtype (bool → uchar,
            float16 → float, int64 → int when it fits; ``[N, M]`` extras become ``name_0 …``).
        path: the output file.
        metadata: recorded in ``comment animus3d …`` lines (frame, colour space, units, name).
        ascii: write ``format ascii 1.0`` instead of binary little-endian.

    Every ``opacity`` and ``scale`` written is finite, also for the endpoints that have no finite
    raw value (:func:`animus3d_io.activations.logit` and ``log_scale``): α = 1 is written as
    ``logit(1 − 2⁻²⁴)`` = 16.635532 (the nearest float32 below 1, so ε = 2⁻²⁴ ≈ 6·10⁻⁸), which
    reads back as 0.99999994 here and as exactly 1.0 in a float32 ``1 / (1 + exp(−x))``; α = 0 is
    written as ``logit(2⁻¹²⁶)`` = −87.33655 (the smallest normal float32), which reads back as
    1.18·10⁻³⁸; σ = 0 is written as ``log(2⁻¹²⁶)``. So an asset read from a file with ``±inf``
    opacity logits is saved with finite ones, and a second round trip changes nothing (both read-back
    values map to the same logits again). This is documented, not silent: the change is one float32
    ulp of α, within the α round-trip tolerance of ``docs/formats/ply.md``.
    """
    metadata = metadata or Metadata()
    fields, columns, filler = _columns(splats)
    encoding = "ascii" if ascii else "binary_little_endian"
    head = _header_bytes(fields, splats.count, metadata, encoding, filler)
    encoder = Encoder(splats, fields, columns)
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


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write an asset's canonical splats as one PLY (the registry's writer entry point).

    The data is written in RDF (COLMAP), the frame every PLY consumer assumes: an asset in another
    frame (a Y-up USD or glTF asset) is rotated first, SH included (:func:`in_ply_frame`), and the
    header's ``comment animus3d frame RDF`` says so. ``frame="asset"`` keeps the asset's own frame.
    An animated asset's motion cannot live in one PLY: it is left out with a warning that
    names the ``ply-sequence`` format, which keeps it.

    Args:
        asset: the asset.
        path: the final ``.ply`` path; the data goes to ``stage.reserve(path)``.
        stage: the save's :class:`~animus3d_io.atomic.Stage`.
        **options: see :class:`~animus3d_io.formats.ply_options.PlyWriteOptions` (``ascii``, ``frame``);
            strings such as ``"false"`` are parsed, never taken as truthy.

    Raises:
        OptionError: an unknown option or a value that does not fit (names the valid options).
    """
    opts = PlyWriteOptions.parse(options, path=path)
    if asset.motion is not None:
        warnings.warn(
            f"{path}: a single PLY holds only the canonical splats; the motion "
            f"({asset.motion.kind}) is not written. Save to a folder (format 'ply-sequence') "
            "to keep it.",
            stacklevel=3,
        )
    asset = in_ply_frame(asset.replace(motion=None), opts.frame)
    write_splats(asset.splats, stage.reserve(path), asset.metadata, ascii=opts.ascii)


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
    if is_packed(header):
        return validate_packed(path, header)
    layout, errors = layout_errors(header, path)
    errors += size_errors(header, path, path.stat().st_size)
    if errors or layout is None:
        return [_problem(e, "ply.header") for e in errors]
    notes = [_problem(w, "ply", "warning") for w in unread_notes(header, path)]
    try:
        return decode(path, header, layout, collect=True).problems() + notes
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
            while (
                j + 1 < len(props)
                and props[j + 1].name == f"{stem}_{int(num) + j + 1 - i}"
                and props[j + 1].dtype == props[i].dtype
            ):
                j += 1
        words.append(props[i].name if j == i else f"{props[i].name}..{props[j].name.rpartition('_')[2]}")
        i = j + 1
    types = sorted({p.type_name for p in props})
    return " ".join(words) + f" ({len(props)} × {'/'.join(types)})"


def describe(path: str | Path) -> dict[str, str]:
    """Lines for ``animus3d info``: encoding, elements, vertex properties, SH degree, comments."""
    path = Path(path)
    header = read_header(path)
    out = {
        "ply encoding": f"{header.encoding} {header.version}",
        "ply elements": ", ".join(f"{e.name} × {e.count}" for e in header.elements) or "none",
    }
    vertex = header.element(ELEMENT)
    if is_packed(header):
        out.update(describe_packed(header, path))
    elif vertex is not None:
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
