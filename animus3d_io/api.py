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
        **options: passed to the format's reader (see each format's docs).

    Returns:
        The asset, with its coordinate frame recorded in ``asset.metadata.frame``.

    Raises:
        FileNotFoundError: the path does not exist.
        UnknownFormatError: no format matches; the message lists the known ones.
        MissingDependencyError: the format's library is missing; the message names the pip extra.
        FormatError: the file is malformed; the message locates the problem.
    """
    p = Path(path)
    entry = by_name(format) if format else detect_for_reading(p)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    return entry.load_module().read(p, **options)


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
        **options: passed to the format's writer.
    """
    p = Path(path)
    entry = by_name(format) if format else detect_for_writing(p)
    module = entry.load_module()
    if validate:
        ensure_valid(asset, source=str(p))
    with staged() as stage:
        module.write(asset, p, stage, **options)
        outputs = stage.outputs
    return outputs
