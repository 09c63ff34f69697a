"""Checking a motion field's config JSON against ``schemas/motion_field_config.schema.json``."""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any

SCHEMA_NAME = "motion_field_config.schema.json"


def schema_path() -> Path:
    """Where the JSON Schema lives (``animus3d_io/schemas`` links to the repository's ``schemas/``)."""
    return Path(__file__).resolve().parent.parent / "schemas" / SCHEMA_NAME


@lru_cache(maxsize=1)
def _validator() -> Any:
    import jsonschema

    schema = json.loads(schema_path().read_text(encoding="utf-8"))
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
