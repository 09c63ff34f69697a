"""Cheap checks of a USD file before OpenUSD parses it, for the hostile inputs known to crash or stall it.

OpenUSD 26.11's parsers trust their input in ways a hostile file can use:

- the ``.usda`` parser recurses once per nesting level of ``{``, ``(`` and ``[``: about 50,000
  nested dictionaries overflow the 8 MiB stack and kill the process (SIGSEGV);
- the ``.usdc`` (crate) reader allocates and loops over counts read from the file (tokens,
  strings, fields, field sets, paths, specs) before checking them against the bytes it holds: a
  count of 2³¹ in a 700-byte section stalls it for minutes.

:func:`check_usd_file` refuses both classes with a located :class:`~animus3d_io.errors.FormatError`,
without importing ``pxr``: the nesting depth of a ``.usda`` text (outside strings, comments and asset
paths), and the crate's bootstrap header (magic ``PXR-USDC``, version, table-of-contents offset), its
table of contents (every section inside the file) and the count at the head of each structural
section (no more than its bytes can encode). A ``.usdz`` package has each of its layers checked the
same way. Only headers are read, and the text of ``.usda`` layers; ``bench/usd_isolation.py``
measures the cost.

Other crash classes (a corrupt value deep inside a crate, a layer that a file references) are not
found this way: for those, :mod:`animus3d_io.isolation` runs the parser in a child process, so that a
crash becomes a located error too (``animus3d info``, ``validate`` and ``convert`` always do; the
Python API does with ``load(path, isolate=True)``).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

from ..errors import FormatError

MAX_USDA_NESTING = 1000
"""Deepest ``{ ( [`` nesting accepted in a ``.usda`` layer (real files nest a few dozen levels; the
parser crashes beyond tens of thousands)."""

CRATE_MAGIC = b"PXR-USDC"
CRATE_MAX_MINOR = 31
"""Crate versions accepted: ``0.x.y`` with ``x`` up to this. OpenUSD 26.11 writes 0.8.0 and refuses
versions newer than it reads by itself; the bound only keeps nonsense from reaching it."""
CRATE_SECTIONS = ("TOKENS", "STRINGS", "FIELDS", "FIELDSETS", "PATHS", "SPECS")
"""The structural sections whose counts are checked (the six OpenUSD 26.11 writes)."""
MAX_SECTIONS = 64
"""Most entries a crate's table of contents may list."""
MAX_COUNT_PER_BYTE = 1024
"""Most values one byte of a compressed structural section can encode: integer coding spends at
least 2 bits per value and LZ4 expands at most 255 times, and 4 · 255 < 1024."""
MAX_PACKAGE_ENTRIES = 65536
"""Most files a ``.usdz`` may hold."""

_BOOT = struct.Struct("<8s8Bq")  # ident, version[8] (major, minor, patch, unused …), tocOffset
_BOOT_SIZE = 88  # the above and eight reserved int64
_SECTION = struct.Struct("<16sqq")  # name, start, size
_ZIP_LOCAL = struct.Struct("<4sHHHHHIIIHH")  # signature … name length, extra length (30 bytes)
_ZIP_MAGIC = b"PK\x03\x04"
_CHUNK = 1 << 24
_BRACKETS = b"{([})]"
_NOT_BRACKETS = bytes(c for c in range(256) if c not in _BRACKETS)
_AS_STEP = bytes.maketrans(_BRACKETS, b"\x01\x01\x01\xff\xff\xff")
"""Maps an opening bracket to the int8 +1 and a closing one to -1, for ``translate``."""


def check_usd_file(path: str | Path) -> None:
    """Refuse a USD file (``.usda``, ``.usdc``, ``.usdz``, ``.usd``) that would crash or stall OpenUSD's parser.

    The kind is told by the magic bytes; a file with none of ``#usda``, ``PXR-USDC`` and a zip
    header is left to USD, which refuses it itself. A layer inside a package is named the way USD
    names it, ``package.usdz[layer.usdc]``.

    Raises:
        FormatError: naming the file (and the layer), the structure and the offending value.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        size = fh.seek(0, 2)
        _check_window(fh, 0, size, _Where(path), depth=0)


class _Where:
    """The file, and the layer inside a package, that a check looks at (for its errors)."""

    def __init__(self, path: Path, layer: str | None = None) -> None:
        self.path, self.layer = path, layer

    def inside(self, layer: str) -> _Where:
        return _Where(self.path, layer if self.layer is None else f"{self.layer}[{layer}]")

    def error(self, message: str, element: str | None = None, value: object = None) -> FormatError:
        shown = self.path if self.layer is None else f"{self.path}[{self.layer}]"
        return FormatError(message, path=shown, element=element, value=value)


def _check_window(fh: BinaryIO, start: int, size: int, where: _Where, depth: int) -> None:
    fh.seek(start)
    head = fh.read(8)
    if head.startswith(CRATE_MAGIC):
        _check_crate(fh, start, size, where)
    elif head.startswith(b"#usda"):
        _check_usda(fh, start, size, where)
    elif head.startswith(_ZIP_MAGIC) and depth < 2:
        _check_package(fh, start, size, where, depth)


# ---------------------------------------------------------------------------------------- usda
def _masked_spans(text: bytes | bytearray) -> Iterator[tuple[int, int]]:
    """``(begin, end)`` of each string, comment and asset path in ``text``, in order.

    Strings are ``"…"`` and ``'…'`` (one line, backslash escapes) or ``\"\"\"…\"\"\"`` and ``'''…'''``;
    comments run from ``#`` to the end of the line; asset paths are ``@…@`` or ``@@@…@@@``. Each
    kind is found with ``bytes.find`` (memchr speed), never a regex over the whole text.
    """
    stop = len(text)
    nxt = {ch: text.find(ch) for ch in (b'"', b"'", b"#", b"@")}
    while True:
        live = [(pos, ch) for ch, pos in nxt.items() if pos >= 0]
        if not live:
            return
        begin, ch = min(live)
        if ch == b"#":
            end = text.find(b"\n", begin)
        elif ch == b"@":
            triple = text.startswith(b"@@@", begin)
            end = text.find(b"@@@" if triple else b"@", begin + (3 if triple else 1))
            end = end + (3 if triple else 1) if end >= 0 else -1
        elif text.startswith(ch * 3, begin):
            end = text.find(ch * 3, begin + 3)
            end = end + 3 if end >= 0 else -1
        else:
            end = _string_end(text, begin, ch)
        end = stop if end < 0 else end
        yield begin, end
        for key, pos in nxt.items():
            if 0 <= pos < end:
                nxt[key] = text.find(key, end)


def _string_end(text: bytes | bytearray, begin: int, quote: bytes) -> int:
    """Where the one-line string opened at ``begin`` ends (after its quote), or its line ends when left open."""
    line_end = text.find(b"\n", begin)
    pos = begin
    while True:
        pos = text.find(quote, pos + 1)
        if pos < 0 or 0 <= line_end < pos:
            return line_end
        slashes = 0
        while text[pos - 1 - slashes] == 0x5C:  # backslash
            slashes += 1
        if slashes % 2 == 0:
            return pos + 1


def usda_nesting(text: bytes | bytearray, limit: int = MAX_USDA_NESTING) -> tuple[int, int]:
    """``(deepest nesting seen, offset where it first passed limit, or -1)`` of ``{ ( [`` in ``text``.

    Brackets inside strings, comments and asset paths do not count; the scan stops at the first
    offset past ``limit``. Each 16 MiB chunk is reduced to its brackets with ``bytes.translate`` and
    summed with numpy, at about 400 MB/s.

    >>> usda_nesting(b'#usda 1.0 (\\n(\\n) def "a[" { int[] x = [1, 2] }')
    (2, -1)
    >>> usda_nesting(b"[[[[]]]]", limit=3)
    (4, 3)
    """
    spans = _masked_spans(text)
    pending = next(spans, None)
    depth, deepest, view = 0, 0, memoryview(text)
    for lo in range(0, len(text), _CHUNK):
        hi = min(lo + _CHUNK, len(text))
        pieces, cur = [], lo  # (start, bytes) of the chunk's text outside spans
        while pending is not None and pending[0] < hi:
            a, b = max(pending[0], cur), min(pending[1], hi)
            if a > cur:
                pieces.append((cur, view[cur:a]))
            cur = max(cur, b)
            if pending[1] > hi:
                break  # the span goes on in the next chunk
            pending = next(spans, None)
        if cur < hi:
            pieces.append((cur, view[cur:hi]))
        kept = b"".join(piece for _, piece in pieces)  # bytes.translate is twice bytearray's speed
        steps = np.frombuffer(kept.translate(_AS_STEP, _NOT_BRACKETS), np.int8)
        if not len(steps):
            continue
        run = np.cumsum(steps, dtype=np.int32)
        run += depth
        top = int(run.max())
        if top > limit:
            return top, _nth_bracket(pieces, int(np.argmax(run > limit)))
        deepest, depth = max(deepest, top), int(run[-1])
    return deepest, -1


def _nth_bracket(pieces: list[tuple[int, memoryview]], nth: int) -> int:
    """The offset of the ``nth`` bracket (counting from 0) in ``pieces`` ``[(offset, text)]``."""
    brackets = np.frombuffer(_BRACKETS, np.uint8)
    for start, piece in pieces:
        at = np.flatnonzero(np.isin(np.frombuffer(piece, np.uint8), brackets))
        if nth < len(at):
            return start + int(at[nth])
        nth -= len(at)
    return pieces[-1][0] if pieces else 0


def _check_usda(fh: BinaryIO, start: int, size: int, where: _Where) -> None:
    fh.seek(start)
    text = fh.read(size)
    _, at = usda_nesting(text)
    if at >= 0:
        line = text.count(b"\n", 0, at) + 1
        raise where.error(
            f"line {line}: brackets ({{, ( or [) nest deeper than {MAX_USDA_NESTING} levels; "
            "OpenUSD's usda parser recurses once per level and crashes on such files, so the file "
            "is not opened"
        )


# --------------------------------------------------------------------------------------- crate
def _check_crate(fh: BinaryIO, start: int, size: int, where: _Where) -> None:
    """The bootstrap header, the table of contents and the count at the head of each section."""
    header, contents = "crate header", "crate table of contents"
    if size < _BOOT_SIZE:
        raise where.error(f"{size} bytes: too short for the {_BOOT_SIZE}-byte usdc bootstrap header", header, size)
    fh.seek(start)
    ident, major, minor, patch, *_unused, toc = _BOOT.unpack(fh.read(_BOOT.size))
    if ident != CRATE_MAGIC:
        raise where.error("not a usdc crate (no PXR-USDC magic)", header)
    if major != 0 or minor > CRATE_MAX_MINOR:
        raise where.error(
            f"crate version {major}.{minor}.{patch}: not a version OpenUSD writes", header, f"{major}.{minor}.{patch}"
        )
    if not _BOOT_SIZE <= toc <= size - 8:
        raise where.error(f"the table of contents is at byte {toc}, outside the {size}-byte crate", header, toc)
    fh.seek(start + toc)
    (count,) = struct.unpack("<Q", fh.read(8))
    if count > MAX_SECTIONS or toc + 8 + count * _SECTION.size > size:
        raise where.error(
            f"{count} sections listed; a crate lists at most {MAX_SECTIONS}, and their entries must fit in the file",
            contents,
            count,
        )
    sections: dict[str, tuple[int, int]] = {}
    for i in range(count):
        raw, begin, length = _SECTION.unpack(fh.read(_SECTION.size))
        name = raw.split(b"\0", 1)[0].decode("ascii", errors="replace")
        if name in sections:
            raise where.error(f"section {i}: {name!r} is listed twice", contents, name)
        if begin < _BOOT_SIZE or length < 0 or begin + length > size:
            raise where.error(
                f"section {name!r}: bytes {begin}..{begin + length} lie outside the {size}-byte crate", contents, length
            )
        sections[name] = (begin, length)
    compressed = (major, minor) >= (0, 4)
    for name, (begin, length) in sections.items():
        if name not in CRATE_SECTIONS:
            continue
        fh.seek(start + begin)
        head = fh.read(min(length, 24))
        words = struct.unpack(f"<{len(head) // 8}Q", head[: len(head) // 8 * 8])
        problem = _section_problem(name, words, length, compressed)
        if problem is not None:
            raise where.error(f"section {name}: {problem[0]}", "crate section", problem[1])


def _section_problem(name: str, words: tuple[int, ...], length: int, compressed: bool) -> tuple[str, int] | None:
    """Why the counts at the head of a structural section cannot be right, with the count; or None."""
    if not words:
        return None if length == 0 else (f"{length} bytes, too short for its count", length)
    count = words[0]
    if name == "TOKENS":
        if compressed:
            if len(words) < 3:
                return None if count == 0 else (f"{length} bytes, too short for {count} tokens", count)
            raw_bytes, packed = words[1], words[2]
            if packed > length - 24 or raw_bytes > packed * 255 + 16 or count > raw_bytes:
                return (
                    f"{count} tokens in {raw_bytes} bytes compressed to {packed}: more than the section's "
                    f"{length} bytes can hold",
                    count,
                )
            return None
        held = words[1] if len(words) > 1 else 0
        if held > length - 16 or count > held:
            return f"{count} tokens in {held} bytes: more than the section's {length} bytes can hold", count
        return None
    if name == "STRINGS":
        limit = max(length - 8, 0) // 4  # a uint32 token index per string, never compressed
    else:
        limit = length * MAX_COUNT_PER_BYTE if compressed else length // 4
    counts = [count] + ([words[1]] if name == "PATHS" and compressed and len(words) > 1 else [])
    for value in counts:
        if value > limit:
            return f"{value} entries: more than its {length} bytes can hold (at most {limit})", value
    return None


# ---------------------------------------------------------------------------------------- usdz
def _check_package(fh: BinaryIO, start: int, size: int, where: _Where, depth: int) -> None:
    """Every stored layer of a zip package, found by walking its local file headers."""
    pos, seen = 0, 0
    while pos + _ZIP_LOCAL.size <= size:
        fh.seek(start + pos)
        header = fh.read(_ZIP_LOCAL.size)
        if header[:4] != _ZIP_MAGIC:
            return  # the central directory: no more files
        fields = _ZIP_LOCAL.unpack(header)
        flags, method, stored, name_len, extra_len = fields[2], fields[3], fields[7], fields[9], fields[10]
        name = fh.read(name_len).decode("utf-8", errors="replace")
        data = pos + _ZIP_LOCAL.size + name_len + extra_len
        seen += 1
        if seen > MAX_PACKAGE_ENTRIES:
            raise where.error(f"the package holds more than {MAX_PACKAGE_ENTRIES} files", "usdz")
        if flags & 0x08 or data + stored > size:
            return  # sizes after the data, or data past the end: USD refuses the package itself
        if method == 0 and stored:
            _check_window(fh, start + data, stored, where.inside(name), depth + 1)
        pos = data + stored
