"""SPZ's byte layouts: the headers, the gzip body of versions 2–3, and the NGSP header, table of contents
and zstd streams of version 4. Blocks of attribute bytes go in and out; :mod:`.spz_codec` turns them into
arrays.

Version 2 and 3 files are one gzip stream holding a 16-byte header (``NGSP`` magic, u32 version,
u32 point count, u8 SH degree, u8 fractional bits, u8 flags, u8 reserved), then the attribute blocks
back to back (positions, alphas, colours, scales, rotations, SH), then extension records when flag
``0x2`` is set. Version 4 files start with a 32-byte plaintext header (the same fields, then u8 stream
count, u32 offset of the table of contents, 12 reserved bytes), the extension records (flag ``0x2``)
up to that offset, a table of contents of one ``(u64 compressed, u64 uncompressed)`` pair per stream,
and the streams, each zstd-compressed on its own; a block of 0 bytes (SH at degree 0) has no stream.

Every size a file states is checked against the bytes there before anything is allocated or
decompressed: a point count against the file's length (at most 1024:1 compression of 9 bytes a point,
the reference reader's bound), the table of contents against the file's end, each stream's stated size
against what its point count needs, and each decompressed stream against its stated size (reading
stops one byte past it). ``zstandard`` is imported only to read or write version 4.
"""

from __future__ import annotations

import gzip
import struct
import zlib
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np

from ..errors import FormatError, MissingDependencyError
from .spz_codec import POSITION_BYTES, SH_DIMS

MAGIC = b"NGSP"
"""The first four bytes of a version-4 file, and of the decompressed stream of versions 2–3."""
GZIP_MAGIC = b"\x1f\x8b"
"""The first two bytes of a version 2–3 file (a gzip stream)."""
LEGACY_HEADER = struct.Struct("<4sIIBBBB")
"""Versions 2–3: magic, version, points, SH degree, fractional bits, flags, reserved (16 bytes)."""
NGSP_HEADER = struct.Struct("<4sIIBBBBI12s")
"""Version 4: magic, version, points, SH degree, fractional bits, flags, streams, TOC offset, reserved (32 bytes)."""
TOC_ENTRY = struct.Struct("<QQ")
"""One table-of-contents entry: compressed and uncompressed size of a stream."""
RECORD_HEAD = struct.Struct("<II")
"""An extension record's type and payload length; ``length`` payload bytes follow."""
FLAG_ANTIALIASED = 0x1
"""Header flag: the splats were trained with antialiasing (Mip-Splatting)."""
FLAG_EXTENSIONS = 0x2
"""Header flag: extension records follow (v4: between the header and the TOC; v2–3: after the SH)."""
BLOCKS = ("positions", "alphas", "colors", "scales", "rotations", "sh")
"""The attribute blocks, in the order every version stores them."""
READ_VERSIONS = (2, 3, 4)
"""The versions this module reads; it writes 3 and 4."""
MAX_FRACTIONAL_BITS = 23
"""The most fractional bits a 24-bit signed position can have (it then spans ±1)."""
MAX_COMPRESSION_RATIO = 1024
"""A version-4 file of S bytes may declare at most ``S · 1024 / 9`` points (the reference reader's bound)."""
ZSTD_LEVEL = 9
"""The zstd level of the streams we write by default. The reference writer uses 12; on 1M splats at SH degree 3
(``bench/formats.py --spz-levels 9,12``, see ``docs/formats_speed.md``) a save at level 9 takes 0.58× the time of one
at level 12, and its files are 1.5 % larger on capture-like data. ``compression_level=12`` writes the reference's."""
ZSTD_THREADS = -1
"""zstd worker threads per stream (-1: one per CPU). Any count from 1 up writes the same bytes (zstd's
multithreaded mode cuts the input into the same jobs whatever the count), so files do not depend on the machine."""
GZIP_LEVEL = 6
"""The gzip level of the version-3 files we write (zlib's default, as the reference writer uses)."""
STREAM_WORKERS = 4
"""Streams (de)compressed at once, in threads (zstandard releases the GIL while it works)."""


@dataclass(frozen=True)
class Header:
    """The fields every SPZ header has (v4 adds the stream count and the TOC offset).

    Attributes:
        version: 2, 3 or 4.
        num_points: N.
        sh_degree: 0..4.
        fractional_bits: of the 24-bit positions.
        flags: :data:`FLAG_ANTIALIASED` | :data:`FLAG_EXTENSIONS`.
        num_streams: zstd streams (v4), else 0.
        toc_offset: byte offset of the table of contents (v4), else 0.
    """

    version: int
    num_points: int
    sh_degree: int
    fractional_bits: int
    flags: int
    num_streams: int = 0
    toc_offset: int = 0

    @property
    def antialiased(self) -> bool:
        return bool(self.flags & FLAG_ANTIALIASED)


@dataclass(frozen=True)
class ExtensionRecord:
    """One length-delimited extension record: ``type`` (vendor << 16 | id), its payload and where it was."""

    type: int
    payload: bytes
    offset: int


@dataclass
class Container:
    """What an SPZ file holds before its blocks are decoded.

    Attributes:
        header: the header.
        blocks: ``{name: uint8 array}`` for each of :data:`BLOCKS` (empty for SH at degree 0); a
            version-4 stream parsed with an executor is a ``Future`` of it until :meth:`block` waits for it.
        records: the extension records, in file order.
        sizes: ``{name: (compressed, uncompressed)}`` per stream (v4), or ``{"gzip": (…, …)}`` (v2–3).
        notes: what was ignored (trailing bytes, bytes the flags do not claim), for warnings.
    """

    header: Header
    blocks: dict[str, np.ndarray | Future[np.ndarray]]
    records: list[ExtensionRecord] = field(default_factory=list)
    sizes: dict[str, tuple[int, int]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    pending: list[Future[np.ndarray]] = field(default_factory=list)

    def block(self, name: str) -> np.ndarray:
        """Block ``name``'s bytes, waiting for its stream to be inflated if it is still pending."""
        value = self.blocks[name]
        return value.result() if isinstance(value, Future) else value

    def settle(self) -> None:
        """Wait for every pending stream, and raise the error of the first (in file order) that failed."""
        for future in self.pending:
            future.result()


def block_sizes(version: int, num_points: int, sh_degree: int) -> list[tuple[str, int]]:
    """``[(name, bytes)]`` of the six blocks of ``num_points`` splats (rotations: 3 bytes in v2, else 4)."""
    n = num_points
    rotation = 3 if version == 2 else 4
    sizes = [POSITION_BYTES * n, n, 3 * n, 3 * n, rotation * n, 3 * SH_DIMS[sh_degree] * n]
    return list(zip(BLOCKS, sizes))


def zstandard_module() -> ModuleType:
    """``zstandard`` (python-zstandard), or a MissingDependencyError naming the ``spz`` extra."""
    try:
        import zstandard
    except ImportError as exc:
        raise MissingDependencyError(
            f"SPZ version 4 needs the Python module 'zstandard', which is not importable ({exc}); install it "
            "with: pip install 'animus3d[spz]' (versions 2 and 3, gzip streams, need nothing more: write one "
            "with version=3)"
        ) from exc
    return zstandard


# ------------------------------------------------------------------------------------------------ read
def parse(data: bytes, path: Path, executor: Executor | None = None) -> Container:
    """The header, blocks and extension records of an SPZ file's bytes.

    Args:
        data: the file's bytes.
        path: the file, for messages.
        executor: where a version-4 file's streams are inflated. With one, ``parse`` returns as soon as
            they are submitted, and each block is a ``Future`` (:meth:`Container.block` waits for one, and
            :meth:`Container.settle` raises the first stream's error), so a caller can decode one block while
            the next is inflated. Without one, every stream is inflated before ``parse`` returns.

    Raises:
        FormatError: located (the file, the header field, the TOC entry, stream or record, the value).
        MissingDependencyError: a version-4 file and no ``zstandard``.
    """
    if data[:4] == MAGIC:
        return _parse_ngsp(data, path, executor)
    if data[:2] == GZIP_MAGIC:
        return _parse_legacy(data, path)
    raise FormatError(
        f"not an SPZ file: it starts with {data[:4]!r}, neither a gzip stream (1f 8b: versions 2 and 3) nor "
        "b'NGSP' (version 4)",
        path=path,
    )


def _check_fields(version: int, degree: int, bits: int, path: Path, element: str) -> None:
    if version == 1:
        raise FormatError(
            "SPZ version 1 (float16 positions; never released) is not read: this reader reads versions 2, 3 and 4",
            path=path,
            element=element,
            attribute="version",
            value=version,
        )
    if version not in READ_VERSIONS:
        raise FormatError(
            "unsupported SPZ version: this reader reads versions 2, 3 and 4",
            path=path,
            element=element,
            attribute="version",
            value=version,
        )
    if degree >= len(SH_DIMS):
        raise FormatError(
            f"SH degree must be 0..{len(SH_DIMS) - 1}", path=path, element=element, attribute="shDegree", value=degree
        )
    if bits > MAX_FRACTIONAL_BITS:
        raise FormatError(
            f"fractional bits must be 0..{MAX_FRACTIONAL_BITS} (positions are 24-bit signed fixed point)",
            path=path,
            element=element,
            attribute="fractionalBits",
            value=bits,
        )


def _parse_ngsp(data: bytes, path: Path, executor: Executor | None = None) -> Container:
    size = len(data)
    if size < NGSP_HEADER.size:
        raise FormatError(
            f"truncated: the file is {size} bytes, shorter than the {NGSP_HEADER.size}-byte NGSP header", path=path
        )
    _, version, n, degree, bits, flags, num_streams, toc, _ = NGSP_HEADER.unpack_from(data)
    if version in (2, 3):
        raise FormatError(
            "an NGSP (plaintext) header must say version 4; versions 2 and 3 are gzip streams",
            path=path,
            element="header",
            attribute="version",
            value=version,
        )
    _check_fields(version, degree, bits, path, "header")
    if n * POSITION_BYTES > size * MAX_COMPRESSION_RATIO:
        raise FormatError(
            f"more points than a file of {size} bytes can hold (at most {size * MAX_COMPRESSION_RATIO // 9:,}: "
            f"{POSITION_BYTES} bytes a point, compressed at most {MAX_COMPRESSION_RATIO}:1)",
            path=path,
            element="header",
            attribute="numPoints",
            value=n,
        )
    if toc < NGSP_HEADER.size:
        raise FormatError(
            f"the table of contents would start inside the {NGSP_HEADER.size}-byte header",
            path=path,
            element="header",
            attribute="tocByteOffset",
            value=toc,
        )
    toc_end = toc + num_streams * TOC_ENTRY.size
    if toc_end > size:
        raise FormatError(
            f"the table of contents ({num_streams} entries of {TOC_ENTRY.size} bytes at byte {toc}) runs past the "
            f"end of the file ({size} bytes)",
            path=path,
            element="header",
            attribute="tocByteOffset",
            value=toc,
        )
    header = Header(version, n, degree, bits, flags, num_streams, toc)
    out = Container(header, {})
    zone = data[NGSP_HEADER.size : toc]
    if flags & FLAG_EXTENSIONS:
        out.records = parse_records(zone, NGSP_HEADER.size, path, "extension zone")
    elif zone:
        out.notes.append(
            f"the {len(zone)} byte(s) between the header and the table of contents are ignored (the header's "
            "extension flag 0x2 is not set)"
        )
    expected = [(name, nbytes) for name, nbytes in block_sizes(version, n, degree) if nbytes > 0]
    if num_streams != len(expected):
        raise FormatError(
            f"{len(expected)} streams expected for {n} points at SH degree {degree} "
            f"({', '.join(name for name, _ in expected) or 'none'})",
            path=path,
            element="header",
            attribute="numStreams",
            value=num_streams,
        )
    spans = []
    at = toc_end
    for i, (name, nbytes) in enumerate(expected):
        compressed, uncompressed = TOC_ENTRY.unpack_from(data, toc + i * TOC_ENTRY.size)
        where = f"TOC entry {i} ({name})"
        if uncompressed != nbytes:
            raise FormatError(
                f"uncompressed size {uncompressed}, but {n} points need {nbytes} bytes",
                path=path,
                element=where,
                attribute="uncompressedSize",
                value=uncompressed,
            )
        if compressed > size - at:
            raise FormatError(
                f"the stream's {compressed} bytes at byte {at} run past the end of the file ({size} bytes)",
                path=path,
                element=where,
                attribute="compressedSize",
                value=compressed,
            )
        spans.append((name, at, compressed, nbytes))
        at += compressed
    if at != size:
        out.notes.append(f"the {size - at} byte(s) after the last stream (from byte {at}) are ignored")
    view = memoryview(data)

    def inflate(i: int) -> np.ndarray:
        name, start, compressed, nbytes = spans[i]
        return inflate_zstd(view[start : start + compressed], nbytes, path, f"stream {i} ({name}) at byte {start}")

    if executor is not None:
        out.pending = [executor.submit(inflate, i) for i in range(len(spans))]
        blocks: list[np.ndarray | Future[np.ndarray]] = list(out.pending)
    else:
        with ThreadPoolExecutor(max(1, min(STREAM_WORKERS, len(spans)))) as pool:
            blocks = list(pool.map(inflate, range(len(spans))))  # the first stream's error is raised first
    for (name, _, compressed, nbytes), block in zip(spans, blocks):
        out.blocks[name] = block
        out.sizes[name] = (compressed, nbytes)
    for name, _ in block_sizes(version, n, degree):
        out.blocks.setdefault(name, np.zeros(0, np.uint8))
    return out


def inflate_zstd(chunk: bytes | memoryview, expected: int, path: Path, element: str) -> np.ndarray:
    """The ``expected`` bytes a zstd stream (one or more frames, skippable frames skipped) holds, as uint8.

    Reads at most ``expected + 1`` bytes, whatever a frame header claims, straight into one buffer.

    Raises:
        FormatError: not zstd data, or it decompresses to another length than ``expected``.
    """
    zstd = zstandard_module()
    try:
        declared = zstd.frame_content_size(chunk) if len(chunk) else -1
    except zstd.ZstdError:
        declared = -1  # e.g. a skippable frame first: the stream reader decides
    if declared > expected:
        raise FormatError(
            f"its zstd frame declares {declared} bytes; the table of contents says {expected}",
            path=path,
            element=element,
        )
    buffer = bytearray(expected + 1)  # one byte more: a stream that holds more is caught
    target = memoryview(buffer)
    got = 0
    try:
        reader = zstd.ZstdDecompressor().stream_reader(chunk, read_across_frames=True)  # any buffer: no copy
        with reader:
            while got <= expected:
                part = reader.readinto(target[got:])
                if not part:
                    break
                got += part
    except zstd.ZstdError as exc:
        raise FormatError(f"not a valid zstd stream (zstd: {exc})", path=path, element=element) from None
    if got != expected:
        more = "more than" if got > expected else f"{got},"
        raise FormatError(
            f"decompresses to {more} bytes, but the table of contents says {expected}", path=path, element=element
        )
    return np.frombuffer(buffer, np.uint8, count=expected)


def _parse_legacy(data: bytes, path: Path) -> Container:
    inflater = zlib.decompressobj(16 + zlib.MAX_WBITS)
    try:
        body = inflater.decompress(data)
    except zlib.error as exc:
        raise FormatError(f"not a valid gzip stream (zlib: {exc})", path=path, element="gzip stream") from None
    if not inflater.eof:
        raise FormatError(
            f"truncated gzip stream: it ends after {len(body)} decompressed bytes, before its end marker",
            path=path,
            element="gzip stream",
        )
    notes = []
    if inflater.unused_data:
        notes.append(f"the {len(inflater.unused_data)} byte(s) after the gzip stream are ignored")
    if len(body) < LEGACY_HEADER.size:
        raise FormatError(
            f"the decompressed stream is {len(body)} bytes, shorter than the {LEGACY_HEADER.size}-byte SPZ header",
            path=path,
            element="gzip stream",
        )
    magic, version, n, degree, bits, flags, _ = LEGACY_HEADER.unpack_from(body)
    if magic != MAGIC:
        raise FormatError(
            f"the gzip stream holds no SPZ: it starts with {magic!r}, not {MAGIC!r}",
            path=path,
            element="header",
            attribute="magic",
            value=magic,
        )
    _check_fields(version, degree, bits, path, "header")
    if version == 4:
        notes.append("a gzip stream declares version 4 (whose files are NGSP/zstd); read with the version-3 layout")
    sizes = block_sizes(version, n, degree)
    need = sum(nbytes for _, nbytes in sizes)
    have = len(body) - LEGACY_HEADER.size
    if need > have:
        raise FormatError(
            f"{n} points at SH degree {degree} need {need} bytes after the {LEGACY_HEADER.size}-byte header, but "
            f"the decompressed stream holds {have}",
            path=path,
            element="header",
            attribute="numPoints",
            value=n,
        )
    header = Header(version, n, degree, bits, flags)
    out = Container(header, {}, sizes={"gzip": (len(data) - len(inflater.unused_data), len(body))}, notes=notes)
    at = LEGACY_HEADER.size
    for name, nbytes in sizes:
        out.blocks[name] = np.frombuffer(body, np.uint8, nbytes, at)
        at += nbytes
    tail = body[at:]
    if flags & FLAG_EXTENSIONS:
        out.records = parse_records(tail, at, path, "extension records after the SH block")
    elif tail:
        out.notes.append(f"the {len(tail)} decompressed byte(s) after the SH block are ignored")
    return out


def parse_records(zone: bytes, start: int, path: Path, where: str) -> list[ExtensionRecord]:
    """The length-delimited records ``[u32 type][u32 length][payload]`` filling ``zone`` (which began at ``start``).

    Raises:
        FormatError: a record's head or payload runs past the end of the zone.
    """
    records: list[ExtensionRecord] = []
    pos = 0
    while pos < len(zone):
        element = f"extension record {len(records)} at byte {start + pos}"
        left = len(zone) - pos
        if left < RECORD_HEAD.size:
            raise FormatError(
                f"{left} byte(s) left in the {where}, too few for a record's 8-byte type and length",
                path=path,
                element=element,
            )
        kind, length = RECORD_HEAD.unpack_from(zone, pos)
        if length > left - RECORD_HEAD.size:
            raise FormatError(
                f"type 0x{kind:08X}: its {length}-byte payload runs past the end of the {where} "
                f"(byte {start + len(zone)})",
                path=path,
                element=element,
                attribute="byteLength",
                value=length,
            )
        body = zone[pos + RECORD_HEAD.size : pos + RECORD_HEAD.size + length]
        records.append(ExtensionRecord(kind, bytes(body), start + pos))
        pos += RECORD_HEAD.size + length
    return records


# ----------------------------------------------------------------------------------------------- write
def record_bytes(kind: int, payload: bytes) -> bytes:
    """One extension record: type, payload length, payload."""
    return RECORD_HEAD.pack(kind, len(payload)) + payload


def build(header: Header, blocks: dict[str, np.ndarray], records: bytes = b"", level: int | None = None) -> bytes:
    """The bytes of an SPZ file: version 4 (NGSP, zstd) or 3 (gzip), as ``header.version`` says.

    Args:
        header: version, point count, SH degree, fractional bits and flags (the extension flag, the
            stream count and the TOC offset are filled in here).
        blocks: ``{name: uint8 array}`` for every name of :data:`BLOCKS`, sized as :func:`block_sizes`.
        records: the extension records, concatenated (:func:`record_bytes`).
        level: the zstd (v4) or gzip (v3) level; None: :data:`ZSTD_LEVEL` or :data:`GZIP_LEVEL`.
    """
    flags = header.flags | (FLAG_EXTENSIONS if records else 0)
    ordered = [np.ascontiguousarray(blocks[name], np.uint8).tobytes() for name in BLOCKS]
    if header.version < 4:
        fields = (header.version, header.num_points, header.sh_degree, header.fractional_bits, flags, 0)
        head = LEGACY_HEADER.pack(MAGIC, *fields)
        return gzip.compress(head + b"".join(ordered) + records, compresslevel=level or GZIP_LEVEL, mtime=0)
    zstd = zstandard_module()
    raw = [block for block in ordered if block]

    def deflate(block: bytes) -> bytes:  # a compressor per stream: they are not shared between threads
        return zstd.ZstdCompressor(level=level or ZSTD_LEVEL, threads=ZSTD_THREADS).compress(block)

    with ThreadPoolExecutor(max(1, min(STREAM_WORKERS, len(raw)))) as pool:
        streams = list(pool.map(deflate, raw))
    toc = NGSP_HEADER.size + len(records)
    fields = (header.num_points, header.sh_degree, header.fractional_bits, flags, len(streams), toc)
    head = NGSP_HEADER.pack(MAGIC, 4, *fields, bytes(12))
    table = b"".join(TOC_ENTRY.pack(len(s), len(r)) for s, r in zip(streams, raw))
    return head + records + table + b"".join(streams)
