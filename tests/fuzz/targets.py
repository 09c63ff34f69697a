"""The fuzz targets, called in the worker with the input's path.

A target returns None when the input was read and is valid, a short text when it was read but is
invalid (the reader should have refused it), and raises whatever the reader raised; the worker
classifies that (:func:`tests.fuzz.outcomes.classify_exception`).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path
from typing import Any


def _errors(problems: list[Any]) -> str | None:
    bad = [p for p in problems if getattr(p, "severity", "error") == "error"]
    if not bad:
        return None
    return "; ".join(str(p) for p in bad[:3]) + (f" (+{len(bad) - 3} more)" if len(bad) > 3 else "")


def load_asset(path: Path) -> str | None:
    """``animus3d_io.load(path)``, then :func:`animus3d_io.validate` on what it returned."""
    import animus3d_io

    return _errors(animus3d_io.validate(animus3d_io.load(path)))


def load_asset_isolated(path: Path) -> str | None:
    """:func:`load_asset` with ``isolate=True`` (a crash of USD's parser is then our ParserCrashed error)."""
    import animus3d_io

    return _errors(animus3d_io.validate(animus3d_io.load(path, isolate=True)))


def load_motion_field(path: Path) -> str | None:
    """:func:`animus3d_io.field.load_field`, then the field's own problems."""
    from animus3d_io.field import load_field

    return _errors(load_field(path).problems())


@lru_cache(maxsize=1)
def _trainer() -> Any:
    import tempfile

    from animus3d_train.trainer import Trainer

    from .seeds import checkpoint_scene

    config, asset = checkpoint_scene()
    home = os.environ.get("ANIMUS3D_FUZZ_WORKDIR")  # the worker's own folder, removed with it
    folder = Path(home) if home else Path(tempfile.mkdtemp(prefix="animus3d-fuzz-trainer-"))
    return Trainer(config, asset, folder / "trainer-run", quiet=True)


def warm_train() -> None:
    """Build the trainer :func:`resume_checkpoint` uses (before the worker caps its memory)."""
    _trainer()


def resume_checkpoint(path: Path) -> str | None:
    """``Trainer.load_checkpoint(path)``: what ``animus3d animate --resume PATH`` runs (verify, fall back, restore)."""
    _trainer().load_checkpoint(path)
    return None
