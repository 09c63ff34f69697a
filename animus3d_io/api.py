"""``load`` and ``save``: the two calls most users need."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from .asset import SplatAsset
from .atomic import staged
from .registry import by_name, detect_for_reading, detect_for_writing
from .validate import ensure_valid


def load(path: str | os.PathLike[str], format: str | None = None, **options: Any) -> SplatAsset:
    """Read a splat asset from any supported file or folder.

    Args:
        path: a file (``.ply``, ``.usda``/``.usdc``/``.usdz``, ``.glb``/``.gltf``) or a PLY-sequence
            folder (or its manifest JSON).
        format: a name from :data:`animus3d_io.registry.FORMATS` to skip detection; by default
            the format is chosen by magic bytes first, then by suffix.
        **options: the format's reader options (its ``read_options`` dataclass in the format table,
            e.g. :class:`~animus3d_io.formats.usd_options.UsdReadOptions`); Python values or strings
            such as ``"false"``, checked and typed before the file is read.

    Returns:
        The asset, with its coordinate frame recorded in ``asset.metadata.frame``.

    Raises:
        FileNotFoundError: the path does not exist.
        UnknownFormatError: no format matches; the message lists the known ones.
        MissingDependencyError: the format's library is missing; the message names the pip extra.
        OptionError: an unknown option or a value that does not fit; the message lists the valid ones.
        FormatError: the file is malformed; the message locates the problem.
    """
    p = Path(path)
    entry = by_name(format) if format else detect_for_reading(p)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    typed = entry.parse_options("read", options, path=p)
    return entry.load_module().read(p, **typed)


def save(
    asset: SplatAsset,
    path: str | os.PathLike[str],
    format: str | None = None,
    *,
    validate: bool = True,
    **options: Any,
) -> list[Path]:
    """Write an asset atomically; returns the paths written.

    Every output goes to a temporary file in the target folder and is renamed into place only
    when the whole write succeeded, so a failed save leaves any existing file untouched.

    Args:
        asset: the asset to write.
        path: the target; the suffix picks the format unless ``format`` is given, and a path
            without a suffix is a PLY-sequence folder.
        format: a format name, overriding the suffix.
        validate: check the asset first and refuse to write an invalid one (default True).
        **options: the format's writer options (its ``write_options`` dataclass in the format table:
            :class:`~animus3d_io.formats.ply_options.PlyWriteOptions`,
            :class:`~animus3d_io.formats.usd_options.UsdWriteOptions`,
            :class:`~animus3d_io.formats.gltf.options.GltfWriteOptions` …); Python values or strings
            such as ``"false"`` (as ``animus3d convert --option`` passes them), checked and typed
            before anything is validated or written.

    Raises:
        OptionError: an unknown option or a value that does not fit; the message names the format,
            the option and the value, and lists the valid options with their types and defaults.
        SaveError: writing failed (e.g. the disk is full): an ``OSError`` whose message starts with
            ``path``; every existing file is left as it was.
    """
    p = Path(path)
    entry = by_name(format) if format else detect_for_writing(p)
    typed = entry.parse_options("write", options, path=p)
    module = entry.load_module()
    if validate:
        ensure_valid(asset, source=str(p))
    with staged(p) as stage:
        module.write(asset, p, stage, **typed)
        outputs = stage.outputs
    return outputs
