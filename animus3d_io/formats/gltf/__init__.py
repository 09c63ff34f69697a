"""glTF 2.0 / GLB with ``KHR_gaussian_splatting``: read, write, sniff, validate, describe.

See ``docs/formats/gltf.md`` for the layout, the animation modes and the tolerances.
"""

from __future__ import annotations

import json
from pathlib import Path

from .extension_check import describe, validate_file
from .options import GltfReadOptions, GltfWriteOptions
from .reader import read
from .writer import write


def sniff(head: bytes, path: Path) -> bool:
    """True for GLB bytes, or for JSON whose top level has an ``"asset"`` object (glTF).

    A PLY-sequence manifest is JSON too, but has no ``asset`` key; when the first 64 bytes are not
    conclusive the whole file is parsed (manifests are small, ``.gltf`` JSON is small too).
    """
    if head.startswith(b"glTF"):
        return True
    if not head.lstrip().startswith(b"{"):
        return False
    if b'"asset"' in head and b'"version"' in head:
        return True  # our writer and most others put the asset object first
    try:
        with open(path, "rb") as fh:
            doc = json.loads(fh.read().decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # not UTF-8 or not JSON (ValueError covers both), or too deep
        return False
    return isinstance(doc, dict) and isinstance(doc.get("asset"), dict) and "version" in doc["asset"]


__all__ = ["GltfReadOptions", "GltfWriteOptions", "describe", "read", "sniff", "validate_file", "write"]
