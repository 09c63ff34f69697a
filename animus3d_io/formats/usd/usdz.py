"""usdz packages: written with USD's own zip writer, checked by reading the zip headers ourselves.

USD's packaging rules for ``.usdz``: an uncompressed (stored) zip, no encryption, the first file
a USD layer (the package's root), and every file's data starting at a multiple of 64 bytes from
the start of the archive, so that a reader can map it in place. :func:`write_usdz` uses
``Sdf.ZipFileWriter``, which pads each local header's extra field to that alignment;
:func:`package_problems` re-checks a file byte by byte without trusting any size field it has
not checked against the file's length.
"""

from __future__ import annotations

import errno
import os
import re
import struct
import zipfile
from pathlib import Path

from ...errors import FormatError, Problem

ALIGNMENT = 64
LOCAL_HEADER = b"PK\x03\x04"
_LOCAL_FMT = "<4sHHHHHIIIHH"  # signature … name length, extra length (30 bytes)
_LOCAL_SIZE = struct.calcsize(_LOCAL_FMT)
USD_LAYER_SUFFIXES = (".usda", ".usdc", ".usd")


def write_usdz(layer_file: Path, out: Path, target: Path | None = None) -> None:
    """Package ``layer_file`` (a usdc/usda layer with no external dependencies) as ``out``, and check it.

    The layer is stored under its own file name; ``out`` may have any name. USD's writer puts its
    own temporary file beside ``out`` (``<stem>.XXXXXX``), so ``out`` should be in a folder the
    caller owns (the atomic save's scratch folder).

    ``Sdf.ZipFileWriter.Save`` returns True even when the disk filled up under it (it does not
    check its writes), which once let a full disk replace a good ``.usdz`` by a truncated one. So
    the package is read back: the zip directory must be whole and name exactly the layer, with its
    size, stored, and every entry's CRC must match its data.

    Args:
        layer_file: the layer to package.
        out: the package to write.
        target: the path the user asked for, named by errors (default ``out``).

    Raises:
        SaveError: USD refused the layer or the file, or the package read back is incomplete.
    """
    from pxr import Sdf, Tf

    from ...atomic import SaveError

    target = out if target is None else target
    try:
        writer = Sdf.ZipFileWriter.CreateNew(str(out))
        if not writer.AddFile(str(layer_file), layer_file.name):
            writer.Discard()
            raise SaveError(target, f"USD's zip writer refused the layer {layer_file.name!r}", code=full_disk_code(out))
        if not writer.Save():
            raise SaveError(target, "USD's zip writer could not write the package", code=full_disk_code(out))
    except Tf.ErrorException as exc:
        raise SaveError(target, f"USD's zip writer failed: {tf_message(exc)}", code=full_disk_code(out)) from exc
    problem = _incomplete(out, layer_file)
    if problem is not None:
        code = full_disk_code(out)
        hint = "; the disk is full" if code == errno.ENOSPC else ""
        raise SaveError(
            target,
            f"USD's zip writer reported success, but the package it wrote is incomplete ({problem}){hint}",
            code=code,
        )


def _incomplete(package: Path, layer_file: Path) -> str | None:
    """Why ``package`` is not a whole zip holding exactly ``layer_file`` stored, or None when it is."""
    size = layer_file.stat().st_size
    try:
        with zipfile.ZipFile(package) as zf:
            infos = zf.infolist()
            if [(i.filename, i.file_size, i.compress_type) for i in infos] != [(layer_file.name, size, 0)]:
                found = [(i.filename, i.file_size, i.compress_type) for i in infos]
                return f"expected one stored entry {layer_file.name!r} of {size} bytes, found {found}"
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        written = package.stat().st_size if package.is_file() else 0
        return f"{written} bytes written for a {size}-byte layer: {exc}"
    if bad is not None:
        return f"entry {bad!r} fails its CRC check"
    return None


def full_disk_code(path: Path) -> int | None:
    """``errno.ENOSPC`` when the file system holding ``path`` has (almost) no room left, else None.

    USD reports failed writes as text; this gives its errors the ``errno`` that Python's own would carry.
    """
    try:
        st = os.statvfs(path.parent)
    except (OSError, AttributeError):  # no statvfs on Windows
        return None
    return errno.ENOSPC if st.f_bavail * st.f_frsize < 64 * 1024 else None


UNDECODABLE = "(USD's message quotes bytes of the file that are not UTF-8)"
"""What :func:`tf_text` gives for a diagnostic whose text cannot be decoded."""


def tf_text(exc: BaseException) -> str:
    """``str(exc)`` of a ``Tf.ErrorException``, also when USD's message quotes bytes that are not UTF-8.

    ``str()`` of such an exception raises ``UnicodeDecodeError`` (its diagnostics' ``commentary`` is
    decoded as UTF-8); each undecodable diagnostic becomes :data:`UNDECODABLE` instead.
    """
    try:
        return str(exc)
    except UnicodeDecodeError:
        pass
    parts = []
    for diagnostic in getattr(exc, "args", ()):
        try:
            parts.append(str(getattr(diagnostic, "commentary", diagnostic)))
        except UnicodeDecodeError:
            parts.append(UNDECODABLE)
    return "\n".join(parts) or UNDECODABLE


def tf_message(exc: BaseException) -> str:
    """The distinct messages of a ``Tf.ErrorException`` (which repeats each failed write), on one line."""
    text = tf_text(exc)
    found = re.findall(r"^\s*Error in '.*?' at line \d+ in file .*? : '(.*)'\s*$", text, flags=re.MULTILINE)
    messages = list(dict.fromkeys(m for m in found if m))
    if not messages:
        return " ".join(text.split())[:300]
    return "; ".join(messages[:4]) + (f" (and {len(messages) - 4} more)" if len(messages) > 4 else "")


def local_entries(data: bytes, source: str) -> list[tuple[str, int, int, int]]:
    """``(name, data_offset, size, method)`` of each local file header, in archive order.

    Raises:
        FormatError: a header or its data runs past the end of the file.
    """
    entries = []
    pos = 0
    while data[pos : pos + 4] == LOCAL_HEADER:
        if pos + _LOCAL_SIZE > len(data):
            raise FormatError("zip local header runs past the end of the file", path=source, index=pos, value=len(data))
        fields = struct.unpack_from(_LOCAL_FMT, data, pos)
        flags, method, size, name_len, extra_len = fields[2], fields[3], fields[7], fields[9], fields[10]  # stored size
        name_start = pos + _LOCAL_SIZE
        data_offset = name_start + name_len + extra_len
        if flags & 0x08:
            raise FormatError(
                "zip entry uses a data descriptor (sizes after the data), which usdz forbids",
                path=source,
                index=pos,
                value=flags,
            )
        if data_offset + size > len(data):
            raise FormatError(
                f"zip entry's data ({size} bytes at {data_offset}) runs past the end of the file ({len(data)} bytes)",
                path=source,
                index=pos,
                value=size,
            )
        name = data[name_start : name_start + name_len].decode("utf-8", errors="replace")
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
        out.append(
            Problem(
                f"{where}[{entries[0][0]}]",
                0,
                entries[0][0],
                "the first file of a usdz package must be a USD layer (.usda/.usdc/.usd)",
            )
        )
    for i, (name, offset, _size, method) in enumerate(entries):
        if method != 0:
            out.append(Problem(f"{where}[{name}]", i, method, "compressed entry; usdz requires stored (method 0)"))
        if offset % ALIGNMENT:
            out.append(
                Problem(
                    f"{where}[{name}]",
                    i,
                    offset,
                    f"data starts at byte {offset}, not a multiple of {ALIGNMENT} (usdz byte alignment)",
                )
            )
    return out
