"""A motion field on its own: ``name.safetensors`` (arrays + config) beside ``name.json`` (config).

The ``.safetensors`` file is written with ``safetensors.numpy`` (no torch) and is complete: its
header metadata holds the config JSON under :data:`METADATA_KEY`. The ``.json`` sidecar holds
the same config, pretty-printed, for people and tools; when both are present they must agree.
Both are checked against ``schemas/motion_field_config.schema.json``. Nothing is unpickled.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..atomic import Stage, staged
from ..errors import FormatError
from ..json_text import loads as json_loads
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
    if not isinstance(text, (str, bytes, bytearray)):
        raise FormatError(
            f"motion field config must be JSON text, not {type(text).__name__}", path=source, attribute=attribute
        )
    data = json_loads(text, path=source, what="motion field config", attribute=attribute)
    return config_from_json(data, source, attribute)


def check_parameter_count(
    config: MotionFieldConfig, shapes: Mapping[str, Sequence[int]], source: str | None = None, attribute: str = "config"
) -> None:
    """Refuse a config whose implied arrays are not the ones a file holds, before anything is built.

    The count comes in closed form (:attr:`MotionFieldConfig.num_parameters`), so the check costs
    nothing when it passes; when it fails, the first missing, unexpected or misshapen array is named.

    Args:
        config: the parsed config.
        shapes: name -> shape of every array the file holds (as recorded, nothing read yet).
        source: the file, for the message.
        attribute: where the config sits in the file.

    Raises:
        FormatError: an array the config implies is missing, one it does not imply is present, or
            one has another shape; named, with its shape.
    """
    held = sum(math.prod(int(d) for d in shape) for shape in shapes.values())
    implied = config.num_parameters
    if len(shapes) == config.num_arrays and held == implied:
        return
    expected = config.array_shapes()  # bounded by the config's limits, so cheap to list now
    for name in shapes:
        if name not in expected:
            raise FormatError(
                f"unexpected motion field array (the config implies {len(expected)} arrays named "
                f"like {next(iter(expected))!r})",
                path=source,
                attribute=name,
            )
    for name, shape in expected.items():
        if name not in shapes:
            raise FormatError(f"motion field array missing (shape {list(shape)} expected)", path=source, attribute=name)
        if tuple(int(d) for d in shapes[name]) != shape:
            raise FormatError(f"shape must be {list(shape)}", path=source, attribute=name, value=list(shapes[name]))
    raise FormatError(
        f"the config implies {implied:,} float32 values, the file holds {held:,}",
        path=source,
        attribute=attribute,
        value=held,
    )


def config_from_json(data: Any, source: str | None = None, attribute: str = "config") -> MotionFieldConfig:
    """:meth:`MotionFieldConfig.from_json` with errors as :class:`FormatError` naming ``source``."""
    errors = config_json_errors(data)
    if errors:
        raise FormatError(
            "motion field config does not match motion_field_config.schema.json: " + "; ".join(errors),
            path=source,
            attribute=attribute,
        )
    try:
        return MotionFieldConfig.from_json(data)
    except (ValueError, TypeError, KeyError) as exc:
        raise FormatError(str(exc), path=source, attribute=attribute) from exc


def field_to_bytes(field: MotionField) -> bytes:
    """The field as one safetensors blob (arrays in storage order, config in the metadata)."""
    import safetensors.numpy

    arrays = {name: field.arrays[name] for name in field.config.array_shapes()}
    return safetensors.numpy.save(arrays, metadata={METADATA_KEY: config_dumps(field), "format": CONFIG_FORMAT})


def _header_metadata(data: bytes, source: str | None) -> dict[str, str]:
    if len(data) < 8:
        raise FormatError("too short for a safetensors header (8-byte length missing)", path=source, value=len(data))
    header = _header(data, source)
    meta = header.get("__metadata__", {})
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise FormatError("safetensors __metadata__ must map names to strings", path=source, attribute="header")
    return meta


def _header(data: bytes, source: str | None) -> dict[str, Any]:
    """The safetensors header JSON (checked by :func:`animus3d_io.json_text.loads`)."""
    (size,) = struct.unpack("<Q", data[:8])
    if size > len(data) - 8:
        raise FormatError(
            f"safetensors header length exceeds the {len(data)}-byte data",
            path=source,
            attribute="header length",
            value=size,
        )
    header = json_loads(data[8 : 8 + size], path=source, what="safetensors header", attribute="header")
    if not isinstance(header, dict):
        raise FormatError(
            "safetensors header must be a JSON object", path=source, attribute="header", value=type(header).__name__
        )
    return header


def _tensor_shapes(data: bytes, source: str | None) -> dict[str, list[int]]:
    """name -> shape of every tensor the safetensors header lists (nothing is read or allocated)."""
    shapes = {}
    for name, entry in _header(data, source).items():
        if name == "__metadata__":
            continue
        shape = entry.get("shape") if isinstance(entry, dict) else None
        if not isinstance(shape, list) or not all(isinstance(d, int) and d >= 0 for d in shape):
            raise FormatError(
                "safetensors tensor entry needs a 'shape' list of non-negative integers",
                path=source,
                attribute=f"header[{name!r}]",
                value=shape,
            )
        shapes[name] = shape
    return shapes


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
    chosen = own if own is not None else config
    if chosen is None:
        raise FormatError(f"safetensors metadata has no {METADATA_KEY!r} and no config was given", path=source)
    if own is not None and config is not None and own != config:
        raise FormatError("the blob's embedded config differs from the one given", path=source, attribute=METADATA_KEY)
    check_parameter_count(chosen, _tensor_shapes(bytes(data), source), source)
    try:
        arrays = safetensors.numpy.load(bytes(data))
    except SafetensorError as exc:
        raise FormatError(f"not a readable safetensors blob ({exc})", path=source) from exc
    return MotionField(chosen, arrays, source=source)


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
