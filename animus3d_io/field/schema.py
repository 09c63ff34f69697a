"""Checking a motion field's config JSON against ``schemas/motion_field_config.schema.json``."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, Any

from ..resources import read_schema, schema_file

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

SCHEMA_NAME = "motion_field_config.schema.json"


def schema_path() -> Traversable:
    """The shipped JSON Schema (:func:`animus3d_io.resources.schema_file`)."""
    return schema_file(SCHEMA_NAME)


@lru_cache(maxsize=1)
def _validator() -> Any:
    import jsonschema

    schema = read_schema(SCHEMA_NAME)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def config_json_errors(data: Any) -> list[str]:
    """Every schema violation in ``data``, each as ``"<json path>: value <v>: <reason>"``."""
    out = []
    for err in sorted(_validator().iter_errors(data), key=lambda e: list(map(str, e.absolute_path))):
        where = "/".join(str(p) for p in err.absolute_path) or "<root>"
        value = repr(err.instance)
        value = value if len(value) <= 60 else value[:57] + "..."
        out.append(f"{where}: value {value}: {err.message if len(err.message) < 200 else err.message[:197] + '...'}")
    return out


def check_config_json(data: Any, source: str | None = None) -> None:
    """Raise ValueError listing every schema violation of a motion field config dict."""
    errors = config_json_errors(data)
    if errors:
        head = f"{source}: " if source else ""
        raise ValueError(f"{head}motion field config does not match {SCHEMA_NAME}: " + "; ".join(errors))
