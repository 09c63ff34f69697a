"""``animus3d preview FILE -o out.gif [--size 256] [--views 2] [--fps F] [--no-turntable]``.

Renders any asset animus3d_io loads (PLY, PLY sequence, USD, glTF) with the torch reference
renderer. The object is mapped into the unit box (the box of its means over *every* frame, so a
moving object stays in view and does not jump) and seen from ``--views`` orbit cameras, 90°
apart (360°/views for more than 4), 10° above the equator. An animated asset plays its baked
frames at its fps; a static one spins on a turntable (one turn over ``--frames`` frames) unless
``--no-turntable``. ``.mp4`` needs imageio-ffmpeg; without it the command says to write a ``.gif``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

import animus3d_io
from animus3d_io.asset import SplatAsset
from animus3d_io.motion import BakedMotion
from animus3d_io.splats import Splats

from ..cameras import OrbitCameraConfig, orbit_cameras
from ..media import VIDEO_SUFFIXES, mp4_available, tile_views, write_animation
from ..render import Cameras, SplatTensors, render
from ..unit_box import NormalizeTransform, frame_up_and_front

DEFAULT_FPS = 8.0
"""Playback rate when neither ``--fps`` nor the asset gives one."""

TURNTABLE_FRAMES = 24
"""Frames of one turntable turn of a static asset (default of ``--frames``)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``FILE -o OUT [--size N] [--views K] [--fps F] [--frames N] [--[no-]turntable] [--background R G B]``."""
    parser.add_argument("file", type=Path, help="any file or folder animus3d_io can load")
    parser.add_argument("-o", "--output", type=Path, required=True, help="the .gif (or .mp4, with imageio-ffmpeg)")
    parser.add_argument("--size", type=int, default=256, help="pixels per view (default 256)")
    parser.add_argument("--views", type=int, default=2, help="orbit views side by side (default 2: front and side)")
    parser.add_argument("--fps", type=float, default=None, help="playback rate (default: the asset's, else 8)")
    parser.add_argument(
        "--turntable",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="spin the cameras one turn over the clip (default: on for static assets, off for animated ones)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=TURNTABLE_FRAMES,
        help=f"frames of a static asset's clip (default {TURNTABLE_FRAMES})",
    )
    parser.add_argument("--background", type=float, nargs=3, default=(1.0, 1.0, 1.0), metavar=("R", "G", "B"))


def view_transform(asset: SplatAsset, frames: list[Splats]) -> NormalizeTransform:
    """The similarity that maps the box of the means over all ``frames`` into ``[-0.5, 0.5]³``.

    Raises:
        ValueError: no splats, or a non-finite mean (frame and splat index named).
    """
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    radius_points = []
    for k, f in enumerate(frames):
        means = np.asarray(f.means, np.float64)
        if means.shape[0] == 0:
            raise ValueError(f"animus3d preview: {asset.metadata.name or 'asset'}: no splats to render")
        bad = ~np.isfinite(means).all(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"animus3d preview: frame {k}: means[{i}]: value {means[i].tolist()}: not finite")
        lo, hi = np.minimum(lo, means.min(axis=0)), np.maximum(hi, means.max(axis=0))
        radius_points.append(means)
    extent = float((hi - lo).max())
    scale = 1.0 / extent if extent > 0.0 else 1.0
    centre = 0.5 * (lo + hi)
    radius = max(float(np.linalg.norm((m - centre) * scale, axis=1).max()) for m in radius_points)
    up, front = frame_up_and_front(asset.metadata.frame)
    return NormalizeTransform(
        centre=tuple(float(v) for v in centre), scale=scale, up=up, front=front, bounding_radius=max(radius, 0.5)
    )


def view_azimuths(views: int, start: float = 0.0) -> np.ndarray:
    """``[views]`` azimuths in degrees: 90° apart for up to 4 views, 360°/views for more."""
    if views < 1:
        raise ValueError(f"animus3d preview: --views {views!r}: must be ≥ 1")
    step = 90.0 if views <= 4 else 360.0 / views
    return start + step * np.arange(views, dtype=np.float64)


def orbit_views(camera: OrbitCameraConfig, views: int, turn: float = 0.0) -> Cameras:
    """``views`` cameras at :func:`view_azimuths` (shifted by ``turn`` degrees) and the evaluation elevation."""
    az = torch.as_tensor(view_azimuths(views, camera.evaluation_azimuth + turn))
    el = torch.full_like(az, camera.evaluation_elevation)
    return orbit_cameras(camera, az, el)


def asset_frames(asset: SplatAsset, fps: float | None = None) -> tuple[list[Splats], float | None]:
    """The asset's frames as full :class:`Splats` and their rate.

    An animated asset is resampled at ``fps`` (default: its metadata fps) over its time range when
    its baked frames are not already spaced at that rate, so the clip plays in real time.

    Returns:
        ``(frames, fps)``; a static asset gives ``([splats], None)``.
    """
    baked: BakedMotion | None = asset.baked_motion()
    if baked is None:
        return [asset.splats], None
    rate = fps or asset.metadata.fps
    if baked.num_frames > 1:
        spacing = float(np.diff(baked.times).mean())
        own = 1.0 / spacing if spacing > 0 else None
        if rate is None:
            rate = own
        elif own is not None and abs(own - rate) > 1e-3 * rate:
            baked = baked.resample(rate, asset.splats)
    return [baked.frame_splats(k, asset.splats) for k in range(baked.num_frames)], rate


def render_asset_frames(
    asset: SplatAsset,
    size: int = 256,
    views: int = 2,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    turntable: bool | None = None,
    frames: int = TURNTABLE_FRAMES,
    fps: float | None = None,
) -> tuple[np.ndarray, float]:
    """Render every frame of ``asset`` from ``views`` orbit cameras.

    Args:
        asset: any asset.
        size: pixels per (square) view.
        views: views side by side.
        background: RGB in [0, 1].
        turntable: turn the cameras one full circle over the clip; None = only for static assets.
        frames: frames of a static asset's clip (with or without the turntable).
        fps: frame rate of an animated asset's clip (default: its own).

    Returns:
        ``(frames [F, size, views·size, 3] floats in [0, 1], fps)``.
    """
    if size < 8:
        raise ValueError(f"animus3d preview: --size {size!r}: must be ≥ 8")
    clip, rate = asset_frames(asset, fps)
    static = rate is None
    if static:
        if frames < 1:
            raise ValueError(f"animus3d preview: --frames {frames!r}: must be ≥ 1")
        clip = clip * int(frames)
    spin = static if turntable is None else bool(turntable)
    transform = view_transform(asset, clip)
    camera = OrbitCameraConfig.for_transform(transform, width=int(size), height=int(size))
    bg = torch.tensor(background, dtype=torch.float32)
    out = []
    with torch.no_grad():
        fixed = orbit_views(camera, views)
        for k, f in enumerate(clip):
            cams = orbit_views(camera, views, 360.0 * k / len(clip)) if spin else fixed
            # loaded arrays may be read-only views of the file; torch wants writable ones
            f = f.replace(quats=np.array(f.quats), opacities=np.array(f.opacities), sh=np.array(f.sh))
            st = SplatTensors.from_splats(transform.apply(f))
            out.append(tile_views(render(st, cams, bg).images)[0])
    return np.stack(out), (rate or DEFAULT_FPS)


def run(args: argparse.Namespace) -> int:
    """Render and write the animation; prints what it wrote."""
    suffix = args.output.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        print(f"animus3d preview: error: {args.output}: suffix {suffix!r}: write a .gif (or .mp4)")
        return 2
    if suffix == ".mp4" and not mp4_available():
        print(
            f"animus3d preview: error: {args.output}: .mp4 needs imageio-ffmpeg, which is not installed; "
            "write a .gif instead (e.g. -o preview.gif)"
        )
        return 2
    asset = animus3d_io.load(args.file)
    try:
        frames, fps = render_asset_frames(
            asset, args.size, args.views, tuple(args.background), args.turntable, args.frames, args.fps
        )
    except ValueError as exc:
        print(f"animus3d preview: error: {exc}")
        return 2
    fps = args.fps or fps
    write_animation(frames, args.output, fps=fps)
    kind = "animated" if asset.baked_motion() is not None else "static"
    spin = ", turntable" if (args.turntable if args.turntable is not None else kind == "static") else ""
    print(
        f"animus3d preview: {args.file}: {asset.count} splats, {kind}; {frames.shape[0]} frame(s) at {fps:g} fps, "
        f"{args.views} view(s) at {args.size}²{spin} -> {args.output}"
    )
    return 0
