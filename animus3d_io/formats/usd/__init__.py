"""OpenUSD: ``UsdVol.ParticleField3DGaussianSplat`` with time samples, a Points fallback, usdz.

This package imports ``pxr``; :mod:`animus3d_io` imports it only when a USD file is read or
written (through :mod:`animus3d_io.registry`). Before USD builds its schema registry we register
our codeless schema plugin (``schemas/usd``: ``Animus3DMotionFieldAPI``); when another module
loaded USD first the registration has no effect, and everything still works, because the motion
field is stored as plain namespaced attributes (see :mod:`.field_schema`).

Public hooks (the format-table contract): :func:`read`, :func:`write`, :func:`validate_file`,
:func:`describe`. Layout and rules: ``docs/formats/usd.md``.

The splat schema (``UsdVol.ParticleField3DGaussianSplat``) first shipped in usd-core 26.3: importing
this package, and every write, calls :func:`check_usd_version`, which names the installed version and
the one required instead of failing later with an ``AttributeError`` deep inside the writer.
"""

from __future__ import annotations

from ...resources import schema_dir
from .layout import MIN_USD_VERSION, check_usd_version

check_usd_version()  # before anything touches the splat schema: a clear error on usd-core < 26.3


def _register_schema_plugin() -> bool:
    """Register ``schemas/usd`` with USD's plugin registry; True when our schema is known after."""
    from pxr import Plug, Tf

    directory = schema_dir("usd")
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

__all__ = ["MIN_USD_VERSION", "SCHEMA_REGISTERED", "check_usd_version", "describe", "read", "validate_file", "write"]
