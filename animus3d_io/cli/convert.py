"""``animus3d convert IN OUT``: read any supported file, optionally change its frame, write another."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from ..api import load, save
from ..errors import Animus3DError
from ..frame import CoordinateFrame
from ..transforms import convert_frame


def _option(text: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--option {text!r}: expected key=value, e.g. animation=flipbook")
    return key.strip().replace("-", "_"), value.strip()


def _frame(text: str) -> CoordinateFrame:
    try:
        return CoordinateFrame(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``animus3d convert``."""
    parser.add_argument("input", help="file or PLY-sequence folder to read")
    parser.add_argument("output", help="file or folder to write; the suffix picks the format")
    parser.add_argument("--frame", type=_frame, metavar="CODE",
                        help="convert to this coordinate frame first (e.g. RUB, RFU, RDF); positions, rotations "
                             "and SH are rotated. glTF is always written in glTF's RUB, whatever this says")
    parser.add_argument("--format", metavar="NAME", help="output format name (default: from the suffix)")
    parser.add_argument("--input-format", metavar="NAME", help="input format name (default: detected)")
    parser.add_argument("--option", "-o", action="append", type=_option, default=[], metavar="KEY=VALUE",
                        help="writer option, repeatable (glTF: animation=morph|flipbook, rotation=float|short|byte, "
                             "scale=float|ushort|ubyte, opacity=float|ushort|ubyte, sh_degree=N, "
                             "buffer=external|embedded)")


def run(args: argparse.Namespace) -> int:
    """Convert; prints what was written. Returns 0, or 1 with a located message on failure."""
    try:
        asset = load(args.input, format=args.input_format)
        before = asset.metadata.frame.code
        if args.frame is not None:
            asset = convert_frame(asset, args.frame)
        options: dict[str, Any] = dict(args.option)
        written = save(asset, args.output, format=args.format, **options)
    except (Animus3DError, FileNotFoundError) as exc:
        print(f"animus3d convert: error: {exc}", file=sys.stderr)
        return 1
    frames = asset.baked_motion().num_frames if asset.motion is not None else 0
    change = f", frame {before} → {asset.metadata.frame.code}" if asset.metadata.frame.code != before else ""
    print(f"{args.input} → {', '.join(str(p) for p in written)}: {asset.count} splats, "
          f"SH degree {asset.splats.sh_degree}, {frames} frames{change}")
    return 0
