"""``animus3d``: inspect, validate, convert and (with ``animus3d[train]``) animate splat assets.

Subcommands that need torch (``animate``, ``demo``, ``preview``) live in
``animus3d_train.cli`` and are imported only when called, so the I/O commands run in a DCC's
bare Python.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ..errors import Animus3DError
from ..progress import set_enabled

# name -> (module, help). Each module has ``add_arguments(parser)`` and ``run(args) -> int``.
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("animus3d_io.cli.info", "print what a file holds: splats, SH degree, frames, bounds, frame, memory"),
    "validate": ("animus3d_io.cli.validate_cmd", "check a file and exit non-zero with located messages"),
    "convert": ("animus3d_io.cli.convert", "convert between formats (PLY, PLY sequence, USD, glTF)"),
    "formats": ("animus3d_io.cli.formats_cmd", "list the supported formats and their reader/writer options"),
    "bake": ("animus3d_io.cli.bake", "re-bake an asset's motion field at a frame rate"),
    "animate": ("animus3d_train.cli.animate", "animate a canonical splat object from a text prompt [train]"),
    "demo": ("animus3d_train.cli.demo", "animate the bundled sample on CPU with the reference prior [train]"),
    "preview": ("animus3d_train.cli.preview", "render any asset to a GIF or MP4 [train]"),
}


def _import_command(name: str):
    module_name = COMMANDS[name][0]
    try:
        return importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if module_name.startswith("animus3d_train") and exc.name and not exc.name.startswith("animus3d"):
            raise SystemExit(
                f"animus3d {name}: needs the training extra (missing module {exc.name!r}); "
                "install it with: pip install 'animus3d[train]'"
            ) from exc
        raise


def build_parser(argv: Sequence[str]) -> tuple[argparse.ArgumentParser, str | None]:
    parser = argparse.ArgumentParser(prog="animus3d", description=__doc__.splitlines()[0])
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = next((a for a in argv if a in COMMANDS), None)
    for name, (_, help_text) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            _import_command(name).add_arguments(p)
    return parser, chosen


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``animus3d`` command; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser, chosen = build_parser(argv)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    set_enabled(not args.quiet)
    try:
        return int(_import_command(args.command).run(args) or 0)
    except (Animus3DError, FileNotFoundError, OSError) as exc:
        print(f"animus3d {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
