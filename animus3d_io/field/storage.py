"""A motion field on its own: ``name.safetensors`` (arrays + config) beside ``name.json`` (config).

The ``.safetensors`` file is written with ``safetensors.numpy`` (no torch) and is complete: its
header metadata holds the config JSON under :data:`METADATA_KEY`. The ``.json`` sidecar holds
the same config, pretty-printed, for people and tools; when both are present they must agree.
Both are checked against ``schemas/motion_field_config.schema.json``. Nothing is unpickled.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from ..atomic import Stage, staged
from ..errors import FormatError
from .config import CONFIG_FORMAT, MotionFieldConfig
from .model import MotionField
from .schema import config_json_errors

METADATA_KEY = "animus3d.motion_field.config"
"""safetensors header metadata key holding ``json.dumps(config.to_json())``."""


def config_dumps(field: MotionField) -> str:
    """The config as compact JSON text (what USD/glTF writers and the safetensors header store)."""
    return json.dumps(field.config.to_json(), separators=(",", ":"), sort_keys=True)


def config_loads(text: str | bytes, source: str | None = None, attribute: str = "config") -> MotionFieldConfig:
    """Parse and schema-check config JSON text; errors are :class:`FormatError` naming ``source``."""
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"motion field config is not valid JSON ({exc})", path=source, attribute=attribute) from exc
    return config_from_json(data, source, attribute)


def config_from_json(data: Any, source: str | None = None, attribute: str = "config") -> MotionFieldConfig:
    """:meth:`MotionFieldConfig.from_json` with errors as :class:`FormatError` naming ``source``."""
    errors = config_json_errors(data)
    if errors:
        raise FormatError("motion field config does not match motion_field_config.schema.json: " + "; ".join(errors),
                          path=source, attribute=attribute)
    try:
        return MotionFieldConfig.from_json(data)
    except ValueError as exc:
        raise FormatError(str(exc), path=source, attribute=attribute) from exc


def field_to_bytes(field: MotionField) -> bytes:
    """The field as one safetensors blob (arrays in storage order, config in the metadata)."""
    import safetensors.numpy

    arrays = {name: field.arrays[name] for name in field.config.array_shapes()}
    return safetensors.numpy.save(arrays, metadata={METADATA_KEY: config_dumps(field), "format": CONFIG_FORMAT})


def _header_metadata(data: bytes, source: str | None) -> dict[str, str]:
    if len(data) < 8:
        raise FormatError("too short for a safetensors header (8-byte length missing)", path=source,
                          value=len(data))
    (size,) = struct.unpack("<Q", data[:8])
    if size > len(data) - 8:
        raise FormatError(f"safetensors header length exceeds the {len(data)}-byte data", path=source,
                          attribute="header length", value=size)
    try:
        header = json.loads(data[8:8 + size])
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"safetensors header is not JSON ({exc})", path=source, attribute="header") from exc
    meta = header.get("__metadata__", {}) if isinstance(header, dict) else {}
    return meta if isinstance(meta, dict) else {}


def field_from_bytes(data: bytes, source: str | None = None, config: MotionFieldConfig | None = None) -> MotionField:
    """Inverse of :func:`field_to_bytes`.

    Args:
        data: a safetensors blob.
        source: file name for error messages.
        config: the config to use when the blob's metadata holds none (or to check against).

    Raises:
        FormatError: malformed blob, config missing, mismatching or invalid, or bad arrays.
    """
    import safetensors.numpy
    from safetensors import SafetensorError

    meta = _header_metadata(bytes(data), source)
    own = config_loads(meta[METADATA_KEY], source, f"metadata {METADATA_KEY!r}") if METADATA_KEY in meta else None
    if own is None and config is None:
        raise FormatError(f"safetensors metadata has no {METADATA_KEY!r} and no config was given", path=source)
    if own is not None and config is not None and own != config:
        raise FormatError("the blob's embedded config differs from the one given", path=source,
                          attribute=METADATA_KEY)
    try:
        arrays = safetensors.numpy.load(bytes(data))
    except SafetensorError as exc:
        raise FormatError(f"not a readable safetensors blob ({exc})", path=source) from exc
    return MotionField(own or config, arrays, source=source)


def sidecar_path(path: str | Path) -> Path:
    """``name.json`` beside ``name.safetensors``."""
    return Path(path).with_suffix(".json")


def write_field(field: MotionField, path: Path, stage: Stage) -> list[Path]:
    """Write ``path`` (.safetensors) and its ``.json`` sidecar into paths reserved from ``stage``."""
    path = Path(path)
    if path.suffix.lower() != ".safetensors":
        raise ValueError(f"{path}: a motion field file must end in .safetensors")
    blob = field_to_bytes(field)
    stage.reserve(path).write_bytes(blob)
    text = json.dumps(field.config.to_json(), indent=2, sort_keys=True) + "\n"
    stage.reserve(sidecar_path(path)).write_text(text, encoding="utf-8")
    return [path, sidecar_path(path)]


def save_field(field: MotionField, path: str | Path) -> list[Path]:
    """Save a field atomically as ``path`` (.safetensors) plus ``path.with_suffix('.json')``.

    Returns:
        The two paths written.
    """
    errors = config_json_errors(field.config.to_json())
    if errors:
        raise ValueError(f"{path}: motion field config fails its schema: " + "; ".join(errors))
    with staged() as stage:
        written = write_field(field, Path(path), stage)
    return written


def load_field(path: str | Path) -> MotionField:
    """Load a field saved by :func:`save_field`.

    The config comes from the safetensors metadata; the ``.json`` sidecar, when present, is
    schema-checked and must describe the same config (when the metadata lacks one, the sidecar
    is used).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        FormatError: a malformed file, a config that fails the schema, disagreeing configs, or
            arrays that do not match the config (named, with shape or first bad value).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    side = sidecar_path(path)
    side_config = None
    if side.is_file() and side != path:
        side_config = config_loads(side.read_bytes(), str(side))
    data = path.read_bytes()
    meta = _header_metadata(data, str(path))
    if METADATA_KEY in meta:
        own = config_loads(meta[METADATA_KEY], str(path), f"metadata {METADATA_KEY!r}")
        if side_config is not None and side_config != own:
            raise FormatError(f"config differs from the one in {path.name}'s metadata", path=str(side))
    return field_from_bytes(data, str(path), config=side_config)


def arrays_equal_bits(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    """True when both dicts hold the same names with bit-identical float32 arrays."""
    return a.keys() == b.keys() and all(
        x.dtype == b[k].dtype and x.shape == b[k].shape and x.tobytes() == b[k].tobytes() for k, x in a.items()
    )
