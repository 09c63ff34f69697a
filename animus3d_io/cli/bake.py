"""``animus3d bake IN OUT --fps 30 [--frames N]``: re-bake an asset's motion field and save it.

The input is read as ``info``, ``validate`` and ``convert`` read it: a crash-prone format (USD) in a child
process (:func:`animus3d_io.isolation.contain`), so that a file that crashes OpenUSD's parser gives a
located error instead of killing the command.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..api import load, save
from ..field import field_view, rebake
from ..isolation import contain
from ..registry import by_name, detect_for_reading


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", type=Path, help="an asset holding a motion field (USD or glTF)")
    parser.add_argument("output", type=Path, help="where to write the re-baked asset (any format)")
    rate = parser.add_mutually_exclusive_group()
    rate.add_argument("--fps", type=float, help="frames per second over the field's time range (end kept on a frame)")
    rate.add_argument("--frames", type=int, help="this many evenly spaced frames, both ends included (e.g. 2T-1)")
    parser.add_argument("--format", help="output format name, overriding the output suffix")
    parser.add_argument("--input-format", help="skip detection and read the input as this format")


def run(args: argparse.Namespace) -> int:
    source = by_name(args.input_format) if args.input_format else detect_for_reading(args.input)
    asset = contain(source.name, args.input, load, args.input, format=source.name)  # a USD crash: an error
    if field_view(asset.motion) is None:
        kind = "static" if asset.motion is None else asset.motion.kind
        print(
            f"animus3d bake: error: {args.input}: holds no motion field (its motion is {kind}); "
            "only an asset with a field can be re-baked",
            file=sys.stderr,
        )
        return 1
    try:
        baked_asset = rebake(asset, fps=args.fps, frames=args.frames)
    except ValueError as exc:
        print(f"animus3d bake: error: {exc}", file=sys.stderr)
        return 1
    outputs = save(baked_asset, args.output, format=args.format)
    baked = baked_asset.baked_motion()
    if baked is None:  # rebake always leaves a motion field with baked frames
        print(f"animus3d bake: error: {args.input}: re-baking produced no frames", file=sys.stderr)
        return 1
    t0, t1 = baked.time_range
    print(
        f"baked {baked.num_frames} frames ({t0:.6g} s .. {t1:.6g} s, {baked_asset.metadata.fps:g} fps) "
        f"of {asset.count:,} splats -> {', '.join(str(p) for p in outputs)}"
    )
    return 0
