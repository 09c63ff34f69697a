"""Files shipped inside :mod:`animus3d_io` (the JSON Schemas, the USD schema plugin), found one way.

Every module finds them through :func:`schema_file` (:mod:`importlib.resources`), never by building a path
from ``__file__``: that works from a wheel, an editable install and a zip alike, and a format module needs
no import of the package root to do it.

>>> from animus3d_io.resources import read_schema, schema_file
>>> read_schema("sequence_manifest.schema.json")["type"]
'object'
>>> schema_file("usd/plugInfo.json").is_file()
True
"""

from __future__ import annotations

import json
from functools import reduce
from importlib.resources import files
from operator import truediv
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable  # importlib.abc.Traversable on Python 3.10


def schema_file(name: str) -> Traversable:
    """The shipped file ``animus3d_io/schemas/<name>``; ``name`` may have ``/``, e.g. ``"usd/plugInfo.json"``."""
    return reduce(truediv, name.split("/"), files("animus3d_io") / "schemas")


def read_schema(name: str) -> dict[str, Any]:
    """The JSON document ``animus3d_io/schemas/<name>``, parsed."""
    return json.loads(schema_file(name).read_text(encoding="utf-8"))


def schema_dir(name: str = "") -> Path:
    """``animus3d_io/schemas/<name>`` as a directory on disk, for APIs that want one (USD's plugin registry).

    Raises:
        FileNotFoundError: when the package is not installed as plain files (from a zip, say), naming where
            it looked.
    """
    found = schema_file(name) if name else files("animus3d_io") / "schemas"
    path = Path(str(found))
    if not path.is_dir():
        raise FileNotFoundError(f"{found}: animus3d_io's schemas/{name} is not a directory on disk")
    return path
