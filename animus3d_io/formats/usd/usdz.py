"""usdz packages: written with USD's own zip writer, checked by reading the zip headers ourselves.

USD's packaging rules for ``.usdz``: an uncompressed (stored) zip, no encryption, the first file
a USD layer (the package's root), and every file's data starting at a multiple of 64 bytes from
the start of the archive, so that a reader can map it in place. :func:`write_usdz` uses
``Sdf.ZipFileWriter``, which pads each local header's extra field to that alignment;
:func:`package_problems` re-checks a file byte by byte without trusting any size field it has
not checked against the file's length.
"""

from __future__ import annotations

import struct
from pathlib import Path

from ...errors import FormatError, Problem

ALIGNMENT = 64
LOCAL_HEADER = b"PK\x03\x04"
_LOCAL_FMT = "<4sHHHHHIIIHH"  # signature … name length, extra length (30 bytes)
_LOCAL_SIZE = struct.calcsize(_LOCAL_FMT)
USD_LAYER_SUFFIXES = (".usda", ".usdc", ".usd")


def write_usdz(layer_file: Path, out: Path) -> None:
    """Package ``layer_file`` (a usdc/usda layer with no external dependencies) as ``out``.

    The layer is stored under its own file name; ``out`` may have any name (e.g. a temporary
    one reserved by the atomic save).
    """
    from pxr import Sdf

    writer = Sdf.ZipFileWriter.CreateNew(str(out))
    if not writer.AddFile(str(layer_file), layer_file.name):
        raise FormatError("USD's zip writer refused the layer", path=out, value=layer_file.name)
    writer.Save()


def local_entries(data: bytes, source: str) -> list[tuple[str, int, int, int]]:
    """``(name, data_offset, size, method)`` of each local file header, in archive order.

    Raises:
        FormatError: a header or its data runs past the end of the file.
    """
    entries = []
    pos = 0
    while data[pos:pos + 4] == LOCAL_HEADER:
        if pos + _LOCAL_SIZE > len(data):
            raise FormatError("zip local header runs past the end of the file", path=source, index=pos,
                              value=len(data))
        fields = struct.unpack_from(_LOCAL_FMT, data, pos)
        flags, method, size, name_len, extra_len = fields[2], fields[3], fields[7], fields[9], fields[10]  # stored size
        name_start = pos + _LOCAL_SIZE
        data_offset = name_start + name_len + extra_len
        if flags & 0x08:
            raise FormatError("zip entry uses a data descriptor (sizes after the data), which usdz forbids",
                              path=source, index=pos, value=flags)
        if data_offset + size > len(data):
            raise FormatError(f"zip entry's data ({size} bytes at {data_offset}) runs past the end of the file "
                              f"({len(data)} bytes)", path=source, index=pos, value=size)
        name = data[name_start:name_start + name_len].decode("utf-8", errors="replace")
        entries.append((name, data_offset, size, method))
        pos = data_offset + size
    return entries


def package_problems(path: Path) -> list[Problem]:
    """Every violation of the usdz packaging rules in ``path`` (empty when it complies)."""
    data = Path(path).read_bytes()
    where = f"{path}"
    if not data.startswith(LOCAL_HEADER):
        return [Problem(where, None, data[:4].hex(), "not a zip archive (no local file header at offset 0)")]
    try:
        entries = local_entries(data, where)
    except FormatError as exc:
        return [Problem(where, exc.index, exc.value, exc.reason)]
    out: list[Problem] = []
    if not entries:
        return [Problem(where, None, None, "the package holds no files")]
    if not entries[0][0].lower().endswith(USD_LAYER_SUFFIXES):
        out.append(Problem(f"{where}[{entries[0][0]}]", 0, entries[0][0],
                           "the first file of a usdz package must be a USD layer (.usda/.usdc/.usd)"))
    for i, (name, offset, _size, method) in enumerate(entries):
        if method != 0:
            out.append(Problem(f"{where}[{name}]", i, method, "compressed entry; usdz requires stored (method 0)"))
        if offset % ALIGNMENT:
            out.append(Problem(f"{where}[{name}]", i, offset,
                               f"data starts at byte {offset}, not a multiple of {ALIGNMENT} (usdz byte alignment)"))
    return out
