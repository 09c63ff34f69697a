"""The table of formats: one entry per format, imported lazily.

A format joins the library with one line in :data:`FORMATS`. Its module provides

- ``read(path: Path, **options) -> SplatAsset``
- ``write(asset: SplatAsset, path: Path, stage: Stage, **options) -> None``, which must write
  every output file into a path obtained from ``stage.reserve(final_path)`` (see
  :mod:`animus3d_io.atomic`), never to the final path directly, and any intermediate file (or a
  library's own temporary files) into ``stage.scratch(final_path)``, never the system temp folder;
- optionally ``sniff(head: bytes, path: Path) -> bool``, consulted when several entries' magic
  bytes match (e.g. two JSON-based formats).

The entry names the format's option dataclasses (``read_options`` / ``write_options``, subclasses
of :class:`animus3d_io.options.FormatOptions`, in modules that import no third-party library).
:func:`animus3d_io.load` and :func:`animus3d_io.save` check and type the keyword options against
them before the reader or writer runs, and ``animus3d formats`` lists them.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from .errors import MissingDependencyError, UnknownFormatError

if TYPE_CHECKING:
    from .options import FormatOptions


@dataclass(frozen=True)
class FormatEntry:
    """One row of the format table.

    Attributes:
        name: the name users pass as ``format=``.
        description: one line for ``animus3d formats`` and error messages.
        suffixes: file suffixes (lower case, with the dot) this format reads and writes.
        module: dotted path of the module with ``read`` / ``write``.
        magic: byte prefixes that identify the format's files.
        directory: True when the format's "file" is a folder.
        requires: import names of the third-party libraries the module needs.
        extra: the pip extra that installs them, named in the error when one is missing.
        read_options: ``"module:Class"`` of the reader's options dataclass, or None (options are
            then passed to ``read`` unchecked).
        write_options: ``"module:Class"`` of the writer's options dataclass, or None.
    """

    name: str
    description: str
    suffixes: tuple[str, ...]
    module: str
    magic: tuple[bytes, ...] = ()
    directory: bool = False
    requires: tuple[str, ...] = ()
    extra: str | None = None
    read_options: str | None = None
    write_options: str | None = None

    def options_class(self, role: str) -> type[FormatOptions] | None:
        """The options dataclass of ``role`` (``"read"`` or ``"write"``), or None when the entry names none.

        Its module imports no third-party library, so this works without the format's extra.
        """
        ref = {"read": self.read_options, "write": self.write_options}[role]
        if ref is None:
            return None
        module, _, name = ref.partition(":")
        return getattr(importlib.import_module(module), name)

    def parse_options(
        self, role: str, options: Mapping[str, Any], path: str | os.PathLike[str] | None = None
    ) -> dict[str, Any]:
        """``options`` checked and typed by the ``role`` dataclass: ``{name: typed value}`` for the keys given.

        Raises:
            OptionError: an unknown key or a value that does not fit; the message names the file,
                the format, the option and the value, and lists the valid options.
        """
        cls = self.options_class(role)
        if cls is None:
            return dict(options)
        parsed = cls.parse(options, path=path)
        return {key: getattr(parsed, key) for key in options}

    def load_module(self) -> ModuleType:
        """Import the format's module, turning a missing library into a located install hint."""
        for lib in self.requires:
            try:
                importlib.import_module(lib)
            except ImportError as exc:
                hint = f"pip install 'animus3d[{self.extra}]'" if self.extra else f"pip install {lib}"
                raise MissingDependencyError(
                    f"format {self.name!r} needs the Python module {lib!r}, which is not importable "
                    f"({exc}); install it with: {hint}"
                ) from exc
        return importlib.import_module(self.module)


FORMATS: tuple[FormatEntry, ...] = (
    FormatEntry(
        "ply",
        "INRIA 3DGS PLY (binary either endian, or ASCII)",
        (".ply",),
        "animus3d_io.formats.ply",
        magic=(b"ply\n", b"ply\r\n", b"ply\r"),
        requires=("plyfile",),
        extra="ply",
        read_options="animus3d_io.formats.ply_options:PlyReadOptions",
        write_options="animus3d_io.formats.ply_options:PlyWriteOptions",
    ),
    FormatEntry(
        "ply-sequence",
        "folder of per-frame PLYs with a JSON manifest",
        (".json", ""),
        "animus3d_io.formats.ply_sequence",
        magic=(b"{",),
        directory=True,
        requires=("plyfile", "jsonschema"),
        extra="ply",
        read_options="animus3d_io.formats.ply_options:PlySequenceReadOptions",
        write_options="animus3d_io.formats.ply_options:PlySequenceWriteOptions",
    ),
    FormatEntry(
        "usd",
        "OpenUSD ParticleField3DGaussianSplat with time samples",
        (".usda", ".usdc", ".usdz", ".usd"),
        "animus3d_io.formats.usd",
        magic=(b"#usda", b"PXR-USDC", b"PK\x03\x04"),
        requires=("pxr",),
        extra="usd",
        read_options="animus3d_io.formats.usd_options:UsdReadOptions",
        write_options="animus3d_io.formats.usd_options:UsdWriteOptions",
    ),
    FormatEntry(
        "gltf",
        "glTF 2.0 / GLB with KHR_gaussian_splatting",
        (".glb", ".gltf"),
        "animus3d_io.formats.gltf",
        magic=(b"glTF", b"{"),
        requires=(),
        extra="gltf",
        read_options="animus3d_io.formats.gltf.options:GltfReadOptions",
        write_options="animus3d_io.formats.gltf.options:GltfWriteOptions",
    ),
    FormatEntry(
        "fourdgs",
        "fourdgs .4dgs container (keyframe-delta; static gaussian-birth)",
        (".4dgs",),
        "animus3d_io.formats.fourdgs_format",
        magic=(b"\x894DGS",),
        requires=("fourdgs",),
        extra="fourdgs",
        read_options="animus3d_io.formats.fourdgs_options:FourdgsReadOptions",
        write_options="animus3d_io.formats.fourdgs_options:FourdgsWriteOptions",
    ),
)


def by_name(name: str) -> FormatEntry:
    """The entry called ``name``; raises UnknownFormatError listing the known names."""
    for entry in FORMATS:
        if entry.name == name.lower():
            return entry
    raise UnknownFormatError(f"unknown format {name!r}; known formats: {', '.join(known_names())}")


def known_names() -> list[str]:
    """Every format name in the table."""
    return [e.name for e in FORMATS]


def _by_suffix(path: Path) -> FormatEntry | None:
    suffix = path.suffix.lower()
    for entry in FORMATS:
        if suffix and suffix in entry.suffixes and not (entry.directory and suffix == ".json" and not path.exists()):
            if entry.directory and suffix == "":
                continue
            return entry
    return None


def _describe_known() -> str:
    return "; ".join(f"{e.name} ({', '.join(s for s in e.suffixes if s) or 'folder'})" for e in FORMATS)


def detect_for_reading(path: Path) -> FormatEntry:
    """Choose the reader: a folder's format, else magic bytes, else the suffix.

    Raises:
        FileNotFoundError: ``path`` does not exist.
        UnknownFormatError: nothing matches; the message lists the known formats.
    """
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file or folder")
    if path.is_dir():
        dirs = [e for e in FORMATS if e.directory]
        if dirs:
            return dirs[0]
        raise UnknownFormatError(f"{path}: is a folder, and no format reads folders")
    with open(path, "rb") as fh:
        head = fh.read(64)
    if not head:
        raise UnknownFormatError(f"{path}: the file is empty (0 bytes), so it holds no splats")
    hits = [e for e in FORMATS if any(head.startswith(m) for m in e.magic)]
    if len(hits) > 1:
        suffix_hit = [e for e in hits if path.suffix.lower() in e.suffixes]
        narrowed = []
        for entry in suffix_hit or hits:
            module = entry.load_module()
            sniff = getattr(module, "sniff", None)
            if sniff is None or sniff(head, path):
                narrowed.append(entry)
        hits = narrowed or suffix_hit or hits
    if hits:
        return hits[0]
    by_suffix = _by_suffix(path)
    if by_suffix is not None:
        return by_suffix
    raise UnknownFormatError(
        f"{path}: unrecognised format (its first bytes match no format's magic, and no format reads the suffix "
        f"{path.suffix!r}); known formats: {_describe_known()}"
    )


def detect_for_writing(path: Path) -> FormatEntry:
    """Choose the writer from the suffix; a path with no suffix means a PLY-sequence folder."""
    if path.suffix == "" or (path.exists() and path.is_dir()):
        return by_name("ply-sequence")
    entry = _by_suffix(path)
    if entry is None:
        raise UnknownFormatError(
            f"{path}: cannot tell the format from the suffix {path.suffix!r}; pass format=… "
            f"(--format on the command line) or use one of: {_describe_known()}"
        )
    return entry
