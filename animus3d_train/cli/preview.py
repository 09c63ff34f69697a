"""``animus3d preview FILE -o out.gif``: render any asset animus3d_io loads over its frames."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import animus3d_io
from animus3d_io.splats import Splats

from ..cameras import OrbitCameraConfig, evaluation_orbit, normalize_to_unit_box
from ..media import tile_views, write_gif
from ..render import SplatTensors, render


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``FILE -o OUT.gif [--size N] [--views K] [--fps F] [--background R G B]``."""
    parser.add_argument("file", type=Path, help="any file or folder animus3d_io can load")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the GIF to write")
    parser.add_argument("--size", type=int, default=192, help="pixels per view (default 192)")
    parser.add_argument("--views", type=int, default=2, help="views side by side, 90° apart (default 2)")
    parser.add_argument("--fps", type=float, default=None, help="playback rate (default: the asset's, else 8)")
    parser.add_argument("--background", type=float, nargs=3, default=(1.0, 1.0, 1.0), metavar=("R", "G", "B"))


def render_asset_frames(
    asset: animus3d_io.SplatAsset,
    size: int = 192,
    views: int = 2,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> np.ndarray:
    """``[T, size, views·size, 3]`` renders of every baked frame (one frame when static).

    The object is normalised into the unit box with the canonical frame's transform (so it does
    not jump) and seen from ``views`` orbit cameras 90° apart, 10° above the equator.
    """
    _, transform = normalize_to_unit_box(asset.splats, asset.metadata.frame)
    camera = OrbitCameraConfig.for_transform(transform, width=size, height=size)
    cams = evaluation_orbit(camera, count=4).select(slice(0, max(1, min(views, 4))))
    baked = asset.baked_motion()
    frames: list[Splats] = (
        [asset.splats] if baked is None else [baked.frame(k, asset.splats) for k in range(baked.num_frames)]
    )
    bg = torch.tensor(background, dtype=torch.float32)
    out = []
    with torch.no_grad():
        for f in frames:
            st = SplatTensors.from_splats(transform.apply(f))
            out.append(tile_views(render(st, cams, bg).images)[0])
    return np.stack(out)


def run(args: argparse.Namespace) -> int:
    """Render and write the GIF; prints what it wrote."""
    asset = animus3d_io.load(args.file)
    frames = render_asset_frames(asset, args.size, args.views, tuple(args.background))
    fps = args.fps or asset.metadata.fps or 8.0
    write_gif(frames, args.output, fps=fps)
    print(
        f"animus3d preview: {args.file}: {asset.count} splats, {frames.shape[0]} frame(s), "
        f"{args.views} view(s) at {args.size}² -> {args.output}"
    )
    return 0
