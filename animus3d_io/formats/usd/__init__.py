"""OpenUSD: ``UsdVol.ParticleField3DGaussianSplat`` with time samples, a Points fallback, usdz.

This package imports ``pxr``; :mod:`animus3d_io` imports it only when a USD file is read or
written (through :mod:`animus3d_io.registry`). Before USD builds its schema registry we register
our codeless schema plugin (``schemas/usd``: ``Animus3DMotionFieldAPI``); when another module
loaded USD first the registration has no effect, and everything still works, because the motion
field is stored as plain namespaced attributes (see :mod:`.field_schema`).

Public hooks (the format-table contract): :func:`read`, :func:`write`, :func:`validate_file`,
:func:`describe`. Layout and rules: ``docs/formats/usd.md``.
"""

from __future__ import annotations

from pathlib import Path


def _schema_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "schemas" / "usd"


def _register_schema_plugin() -> bool:
    """Register ``schemas/usd`` with USD's plugin registry; True when our schema is known after."""
    from pxr import Plug, Tf

    directory = _schema_dir()
    if (directory / "plugInfo.json").is_file():
        try:
            Plug.Registry().RegisterPlugins(str(directory))
        except Tf.ErrorException:  # registered twice through PXR_PLUGINPATH_NAME and here: harmless
            pass
    from pxr import Usd

    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("Animus3DMotionFieldAPI") is not None


SCHEMA_REGISTERED = _register_schema_plugin()
"""Whether ``Animus3DMotionFieldAPI`` is a registered schema in this process (informational)."""

from .reader import describe, read  # noqa: E402
from .validator import validate_file  # noqa: E402
from .writer import write  # noqa: E402

__all__ = ["SCHEMA_REGISTERED", "describe", "read", "validate_file", "write"]
