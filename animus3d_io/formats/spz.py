"""Niantic SPZ files (``.spz``), versions 2, 3 and 4, with our own numpy codec.

Reading accepts versions 2 and 3 (one gzip stream) and 4 (the 32-byte ``NGSP`` header, its table of
contents and zstd streams; :mod:`.spz_container`), at SH degree 0 to 4 (band 4 is dropped, with a
warning: the asset holds degree 3 at most). Values are dequantised by :mod:`.spz_codec`. Extension
records that change what the data means are honoured, the coordinate system (the asset's
``metadata.frame``) and the length unit (``meters_per_unit``); the others are skipped by their length,
with a warning naming each (:mod:`.spz_records`). The data is labelled with the file's frame, ``RUB``
unless a record says otherwise (or ``assume_frame`` overrides it); no value moves on reading.

Writing produces version 4 (``version=3`` for a gzip file), always one frame: the asset is turned into
the file's frame first (positions, rotations and SH, exactly: :func:`~animus3d_io.transforms.convert_frame`),
``RUB`` by default, with a coordinate-system record for any other. What SPZ cannot hold (a motion,
extras, values outside its ranges, other units) is listed in one warning, or refused with
``on_loss="error"``; positions beyond the 24-bit range are always refused, naming the
``fractional_bits`` that would hold them. See ``docs/formats/spz.md`` for the mapping and the
quantisation error of each attribute.

``zstandard`` is imported only for version 4, so versions 2 and 3 need nothing beyond numpy.
"""

from __future__ import annotations

import warnings
import zlib
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from ..accel import kernel_lock, kernels
from ..asset import Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..splats import Splats
from ..transforms import convert_frame
from . import spz_codec as codec
from .hashing import source_record_later
from .losses import Losses
from .spz_container import (
    FLAG_ANTIALIASED,
    GZIP_MAGIC,
    MAGIC,
    STREAM_WORKERS,
    Container,
    Header,
    block_sizes,
    build,
    parse,
)
from .spz_options import SpzReadOptions, SpzWriteOptions
from .spz_records import COORDINATE_SYSTEMS, DEFAULT_FRAME, coordinate_system_record, interpret, units_record

__all__ = ["DEFAULT_FRAME", "decode_splats", "describe", "encode", "read", "sniff", "validate_file", "write"]

SNIFF_BYTES = 1 << 16
"""Compressed bytes :func:`sniff` inflates at most to find the ``NGSP`` magic inside a gzip stream."""


# ----------------------------------------------------------------------------------------------- read
def sniff(head: bytes, path: Path) -> bool:
    """True for an NGSP file, or a gzip stream whose first decompressed bytes are ``NGSP``."""
    if head[:4] == MAGIC:
        return True
    if head[:2] != GZIP_MAGIC:
        return False
    with open(path, "rb") as fh:
        chunk = fh.read(SNIFF_BYTES)
    try:
        first = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(chunk, 4)
    except zlib.error:
        return False
    return len(first) < 4 or first == MAGIC  # undecided within the first 64 KiB: let the reader say


def decode_splats(container: Container, executor: Executor | None = None) -> tuple[Splats, list[str]]:
    """The splats of a parsed SPZ file and the notes for warnings (band 4 dropped, overfull rotations).

    The blocks are decoded in threads (numpy releases the GIL), the SH in row ranges of their own. With the
    ``executor`` that :func:`~animus3d_io.formats.spz_container.parse` inflates the streams on, each block is
    decoded as soon as its stream is inflated, while the others still inflate (the decoding tasks are queued
    behind every stream, so none waits for a stream that no thread has taken). With the numba accelerator
    (:mod:`animus3d_io.accel`), versions 3 and 4 are decoded by one kernel once every stream is inflated.
    """
    h = container.header
    n, notes = h.num_points, []
    fast = kernels("spz_kernel") if h.version != 2 else None
    splats, overfull = _decode_numba(container, fast) if fast is not None else _decode_numpy(container, executor)
    if overfull.any():
        rows = np.flatnonzero(overfull)
        notes.append(
            f"rotations: {rows.size} splat(s) (first: splat {int(rows[0])}) store components whose squares sum "
            "above 1, which no writer makes; their derived component is taken as 0 and the quaternion normalised"
        )
    if h.sh_degree == 4:
        notes.append(
            f"SH degree 4: the 9 band-4 coefficients per colour channel are dropped (the asset holds degree 3 "
            f"at most), {27 * n} values in all"
        )
    return splats, notes


def _empty_sh(container: Container) -> np.ndarray:
    """``[N, K, 3]`` float32 for the SH the asset keeps (degree 4 is read as 3)."""
    h = container.header
    return np.empty((h.num_points, codec.SH_DIMS[min(h.sh_degree, 3)] + 1, 3), np.float32)


def _decode_numba(container: Container, fast: ModuleType) -> tuple[Splats, np.ndarray]:
    """Every block decoded by the numba kernel (versions 3 and 4), and the overfull-rotation mask ``[N]``."""
    h = container.header
    n = h.num_points
    blocks = {name: np.ascontiguousarray(container.block(name), np.uint8) for name in container.blocks}
    out = Splats(
        means=np.empty((n, 3), np.float32),
        quats=np.empty((n, 4), np.float32),
        scales=np.empty((n, 3), np.float32),
        opacities=np.empty(n, np.float32),
        sh=_empty_sh(container),
    )
    with kernel_lock:
        overfull = fast.decode(
            blocks["positions"], h.fractional_bits, blocks["scales"], blocks["alphas"], blocks["colors"],
            blocks["rotations"], blocks["sh"], codec.SH_DIMS[h.sh_degree],
            codec._SCALE_LUT, codec._ALPHA_LUT, codec._COLOR_LUT,
            out.means, out.quats, out.scales, out.opacities, out.sh,
        )  # fmt: skip
    mask = codec.decode_rotations(blocks["rotations"])[1] if overfull else np.zeros(n, bool)  # rows, for the note
    return out, mask


def _decode_numpy(container: Container, executor: Executor | None) -> tuple[Splats, np.ndarray]:
    """Every block decoded by :mod:`~animus3d_io.formats.spz_codec`, and the overfull-rotation mask ``[N]``."""
    h = container.header
    n = h.num_points
    sh = _empty_sh(container)  # filled in place: no concatenation

    def sh_rows(start: int, stop: int) -> None:
        codec.decode_colors(container.block("colors")[3 * start : 3 * stop], out=sh[start:stop, 0, :])
        if h.sh_degree == 0:
            return
        rest = np.asarray(container.block("sh"), np.uint8).reshape(n, 3 * codec.SH_DIMS[h.sh_degree])
        if h.sh_degree == 4:
            sh[start:stop, 1:, :] = codec.decode_sh(rest[start:stop], stop - start, 4)[:, : codec.SH_DIMS[3]]
        else:
            codec.decode_sh(rest[start:stop], stop - start, h.sh_degree, out=sh[start:stop, 1:, :])

    rotation_codec = codec.decode_rotations_v2 if h.version == 2 else codec.decode_rotations
    share = -(-n // codec.THREADS) or 1
    pool = executor or ThreadPoolExecutor(codec.THREADS)
    try:
        rotations = pool.submit(lambda: rotation_codec(container.block("rotations")))
        means = pool.submit(lambda: codec.decode_positions(container.block("positions"), h.fractional_bits))
        parts = [pool.submit(sh_rows, a, min(a + share, n)) for a in range(0, n, share)]
        scales = codec.decode_scales(container.block("scales"))
        alphas = codec.decode_alphas(container.block("alphas"))
        for part in parts:
            part.result()
        quats, overfull = rotations.result()
        positions = means.result()
    finally:
        if executor is None:
            pool.shutdown()
    return Splats(means=positions, quats=quats, scales=scales, opacities=alphas, sh=sh), overfull


def read(path: str | Path, *, assume_frame: CoordinateFrame | str | None = None) -> SplatAsset:
    """Read an SPZ file (version 2, 3 or 4) as a static :class:`SplatAsset`.

    Args:
        path: the ``.spz`` file.
        assume_frame: the frame the data is in (a label: no value moves); None: the frame a
            coordinate-system record gives, else ``RUB``, the SPZ default.

    Returns:
        The asset in the file's frame; ``metadata.provenance["spz"]`` holds the version, the
        antialiased flag, the fractional bits and the records that were kept.

    Raises:
        OptionError: ``assume_frame`` is not a frame code.
        FormatError: the file is not a readable SPZ; the message locates the problem.
        MissingDependencyError: a version-4 file and no ``zstandard`` (``pip install 'animus3d[spz]'``).
    """
    path = Path(path)
    opts = SpzReadOptions.parse({"assume_frame": assume_frame}, path=path)
    data = path.read_bytes()
    record = source_record_later(path)  # hashed while the streams are inflated and decoded
    with ThreadPoolExecutor(STREAM_WORKERS) as pool:  # streams inflate while the blocks already here decode
        container = parse(data, path, pool)
        try:
            meaning = interpret(container.records, path, frame_given=opts.assume_frame is not None)
            splats, notes = decode_splats(container, pool)
        except BaseException:
            container.settle()  # a stream that does not inflate is the error to report, the first in file order
            raise
    frame = opts.assume_frame or as_frame(meaning.frame or DEFAULT_FRAME)
    if opts.assume_frame is not None and meaning.frame not in (None, frame.code):
        notes.append(f"the file's coordinate-system record says {meaning.frame}; assume_frame={frame.code} is used")
    for note in container.notes + meaning.notes + notes:
        warnings.warn(f"{path}: {note}", UserWarning, stacklevel=3)
    h = container.header
    spz_record: dict[str, Any] = {
        "version": h.version,
        "antialiased": h.antialiased,
        "fractional_bits": h.fractional_bits,
        **meaning.kept,
    }
    provenance = {**record.result(), "format": "spz", "spz": spz_record}
    metadata = Metadata(
        name=path.stem, frame=frame, meters_per_unit=meaning.meters_per_unit or 1.0, provenance=provenance
    )
    return SplatAsset(splats, None, metadata)


# ---------------------------------------------------------------------------------------------- write
def _stored_frame(option: Any, asset: SplatAsset, path: Path) -> str:
    code = asset.metadata.frame.code if option == "asset" else as_frame(option).code
    if code not in COORDINATE_SYSTEMS:
        raise FormatError(
            f"frame='asset': the asset's frame {code} is none of the 16 SPZ can record "
            f"({', '.join(COORDINATE_SYSTEMS)}); write frame=RUB (the SPZ default) or another of those",
            path=path,
            attribute="metadata.frame",
            value=code,
        )
    return code


def _position_error(means: np.ndarray, outside: np.ndarray, bits: int, path: Path) -> FormatError:
    rows = np.flatnonzero(outside.any(axis=1))
    row = int(rows[0])
    span = float(np.max(np.abs(means.astype(np.float64))))
    fits = [b for b in range(23, 3, -1) if span <= codec.position_limit(b)]
    advice = (
        f"pass fractional_bits={fits[0]} (steps of {2.0 ** -fits[0]:.3g}, range ±{codec.position_limit(fits[0]):g})"
        if fits
        else f"no fractional_bits ≥ 4 holds |{span:g}| (SPZ positions span at most ±{codec.position_limit(4):g})"
    )
    return FormatError(
        f"{rows.size} splat(s) lie beyond ±{codec.position_limit(bits):g}, the range of SPZ's 24-bit positions with "
        f"fractional_bits={bits}; {advice}",
        path=path,
        attribute="means",
        index=row,
        value=means[row].tolist(),
    )


def encode(splats: Splats, path: Path, opts: SpzWriteOptions, losses: Losses) -> dict[str, np.ndarray]:
    """The six attribute blocks of ``splats`` (already in the file's frame), clamps recorded in ``losses``.

    Raises:
        FormatError: a position beyond the 24-bit range (it cannot be clamped without moving the splat).
    """
    positions, outside = codec.encode_positions(splats.means, opts.fractional_bits)
    if outside.any():
        raise _position_error(splats.means, outside, opts.fractional_bits, path)
    scales, out_scales = codec.encode_scales(splats.scales)
    losses.add_clamped(out_scales, "scale", "σ in [e^-10, e^5.94] = [4.5e-5, 379] (u8 log scale)")
    colors, out_colors = codec.encode_colors(splats.sh[:, 0, :])
    losses.add_clamped(out_colors, "DC colour", "±3.33 (colour -0.44..1.44)")
    blocks = {
        "positions": positions,
        "alphas": codec.encode_alphas(splats.opacities),
        "colors": colors,
        "scales": scales,
        "rotations": codec.encode_rotations(splats.quats),
        "sh": np.zeros((splats.count, 0), np.uint8),
    }
    if splats.sh_degree > 0:
        sh, out_sh = codec.encode_sh(splats.sh[:, 1:, :], opts.sh1_bits, opts.sh_rest_bits)
        losses.add_clamped(out_sh, "SH (degree ≥ 1)", "[-1, 0.992]")
        blocks["sh"] = sh
    return blocks


def _metadata_losses(asset: SplatAsset, losses: Losses) -> bytes:
    """The losses of the metadata and extras, and the units record (b"" for metres)."""
    if asset.motion is not None:
        losses.add(
            f"the motion ({asset.motion.kind}): an SPZ file holds one frame, so only the canonical splats are "
            "written (save to a folder, format 'ply-sequence', or to .usdc/.glb to keep it)"
        )
    if asset.splats.extras:
        losses.add(f"the per-splat extras {sorted(asset.splats.extras)}")
    md = asset.metadata
    if md.color_space != "srgb_rec709_display":
        losses.add(f"metadata color_space {md.color_space!r} (SPZ colours are read as 'srgb_rec709_display')")
    units = units_record(md.meters_per_unit)
    if units is None:
        losses.add(
            f"metadata meters_per_unit {md.meters_per_unit:g} (SPZ_ADOBE_units names mm, cm, m and km only; the "
            "values stay in the asset's units and reading assumes metres)"
        )
        units = b""
    return units


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write an asset's canonical splats as one SPZ file (the registry's writer entry point).

    Args:
        asset: the asset, in any frame.
        path: the final ``.spz`` path; the bytes go to ``stage.reserve(path)``.
        stage: the save's :class:`~animus3d_io.atomic.Stage`.
        **options: see :class:`~animus3d_io.formats.spz_options.SpzWriteOptions`.

    Raises:
        OptionError: an unknown option or a value that does not fit.
        FormatError: no splats (SPZ readers refuse an empty file), a position beyond the 24-bit range,
            ``frame="asset"`` for a frame SPZ cannot record, or ``on_loss="error"`` and something would be lost.
        MissingDependencyError: version 4 without ``zstandard``.
    """
    path = Path(path)
    opts = SpzWriteOptions.parse(options, path=path)
    if asset.count == 0:
        raise FormatError("an SPZ file cannot hold 0 splats: SPZ readers refuse a file with no points", path=path)
    losses = Losses(path, opts.on_loss, "SPZ file")
    frame = _stored_frame(opts.frame, asset, path)
    means = asset.splats.means  # checked in the asset's frame, to name its values (a frame change only permutes axes)
    if means.size and float(np.abs(means).max()) >= codec.position_limit(opts.fractional_bits):  # else none is out
        _, outside = codec.encode_positions(means, opts.fractional_bits)
        if outside.any():
            raise _position_error(means, outside, opts.fractional_bits, path)
    units = _metadata_losses(asset, losses)
    stored = convert_frame(asset.replace(motion=None), frame).splats
    if opts.sh_degree is not None and opts.sh_degree < stored.sh_degree:
        stored = stored.with_sh_degree(opts.sh_degree)
    blocks = encode(stored, path, opts, losses)
    losses.report(stacklevel=4)
    antialiased = opts.antialiased
    if antialiased is None:
        spz_record = asset.metadata.provenance.get("spz")
        antialiased = bool(spz_record.get("antialiased", False)) if isinstance(spz_record, dict) else False
    records = (b"" if frame == DEFAULT_FRAME else coordinate_system_record(frame)) + units
    header = Header(
        opts.version, stored.count, stored.sh_degree, opts.fractional_bits, FLAG_ANTIALIASED if antialiased else 0
    )
    blob = build(header, blocks, records, opts.compression_level)
    with open(stage.reserve(path), "wb") as fh:
        fh.write(blob)


# ------------------------------------------------------------------------------- validate / describe
def _as_problem(exc: FormatError) -> Problem:
    where = "spz" if exc.element is None else f"spz.{exc.element}"
    if exc.attribute is not None:
        where = f"{where}.{exc.attribute}"
    return Problem(where, exc.index, exc.value, exc.reason)


def validate_file(path: str | Path) -> list[Problem]:
    """The format-level problems of an SPZ file: structure errors, and what reading would skip (warnings).

    Parses the header, the table of contents, every stream and every extension record; values are
    checked when the file is read (they cannot be out of range: every byte decodes to a valid value).
    """
    path = Path(path)
    try:
        container = parse(path.read_bytes(), path)
        meaning = interpret(container.records, path)
    except FormatError as exc:
        return [_as_problem(exc)]
    notes = container.notes + meaning.notes
    return [Problem("spz", None, None, note, severity="warning") for note in notes]


def describe(path: str | Path) -> dict[str, str]:
    """Lines for ``animus3d info``: version, header, streams (compressed → raw bytes), records, frame."""
    path = Path(path)
    container = parse(path.read_bytes(), path)
    meaning = interpret(container.records, path, frame_given=True)
    h = container.header
    layout = "NGSP header, zstd streams" if h.version == 4 and container.sizes.keys() != {"gzip"} else "gzip"
    out = {
        "spz version": f"{h.version} ({layout})",
        "spz header": f"{h.num_points:,} points, SH degree {h.sh_degree}, {h.fractional_bits} fractional bits, "
        f"antialiased {'yes' if h.antialiased else 'no'}",
        "spz streams": ", ".join(f"{k} {c:,} → {u:,} B" for k, (c, u) in container.sizes.items()) or "none",
        "spz records": "; ".join(meaning.listed) or "none",
    }
    if meaning.frame is None:
        out["spz frame"] = (
            f"{DEFAULT_FRAME}, the SPZ default (no coordinate-system record); splat-transform 3.10 writes RDF data "
            "without one: read such a file with assume_frame=RDF"
        )
    else:
        out["spz frame"] = f"{meaning.frame} (coordinate-system record)"
    expected = sum(s for _, s in block_sizes(h.version, h.num_points, h.sh_degree))
    out["spz raw size"] = f"{expected:,} B ({expected / max(h.num_points, 1):.0f} B a splat)"
    if meaning.meters_per_unit is not None:
        out["spz units"] = f"{meaning.meters_per_unit:g} m per unit (SPZ_ADOBE_units)"
    return out
