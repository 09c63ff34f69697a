"""``animus3d info FILE``: what a file holds."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..api import load
from ..asset import SplatAsset
from ..field import field_view
from ..isolation import contain
from ..progress import progress
from ..registry import by_name, detect_for_reading


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", type=Path, help="a file or PLY-sequence folder")
    parser.add_argument("--format", help="skip detection and read as this format")


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} GiB"


def _box(lo: np.ndarray, hi: np.ndarray) -> str:
    fmt = lambda v: "(" + ", ".join(f"{x:.4g}" for x in v) + ")"  # noqa: E731
    return f"{fmt(lo)} .. {fmt(hi)}"


def bounds_over_time(asset: SplatAsset) -> tuple[np.ndarray, np.ndarray]:
    """``([3], [3])`` min and max of the splat centres over every baked frame (canonical if static)."""
    lo = asset.splats.means.min(axis=0) if asset.count else np.zeros(3, np.float32)
    hi = asset.splats.means.max(axis=0) if asset.count else np.zeros(3, np.float32)
    baked = asset.baked_motion()
    if baked is not None and asset.count:
        for k in progress(range(baked.num_frames), "bounds", baked.num_frames):
            pos = asset.splats.means + baked.offsets[k]
            lo = np.minimum(lo, pos.min(axis=0))
            hi = np.maximum(hi, pos.max(axis=0))
    return lo, hi


def summarize(asset: SplatAsset) -> list[tuple[str, str]]:
    """``(label, text)`` rows describing an asset."""
    md = asset.metadata
    s = asset.splats
    rows = [("name", md.name or "(unnamed)"), ("splats", f"{s.count:,}"), ("SH degree", str(s.sh_degree))]
    if s.extras:
        rows.append(("extras", ", ".join(sorted(s.extras))))
    motion = asset.motion
    baked = asset.baked_motion()
    if motion is None:
        rows.append(("motion", "static"))
    else:
        rows.append(("motion", motion.kind))
        view = field_view(motion)
        if view is not None:
            for key, value in view.field.summary().items():
                rows.append((f"field {key}", str(value)))
        if baked is not None:
            t0, t1 = baked.time_range
            animated = ", ".join(baked.changing)
            rows.append(("frames", f"{baked.num_frames} ({t0:.4g} s .. {t1:.4g} s), animating {animated}"))
    rows.append(("fps", "-" if md.fps is None else f"{md.fps:g}"))
    lo, hi = s.means.min(axis=0) if s.count else np.zeros(3), s.means.max(axis=0) if s.count else np.zeros(3)
    rows.append(("bounds (canonical)", _box(lo, hi)))
    if baked is not None:
        rows.append(("bounds (over time)", _box(*bounds_over_time(asset))))
    rows.append(("frame", f"{md.frame.code}: {md.frame.describe()}"))
    rows.append(("metres per unit", f"{md.meters_per_unit:g}"))
    rows.append(("colour space", md.color_space))
    memory = s.nbytes + (baked.nbytes if baked is not None else 0)
    view = field_view(motion)
    if view is not None:
        memory += view.field.nbytes
    rows.append(("memory", _bytes(memory)))
    return rows


def read_and_describe(path: Path, format_name: str) -> tuple[SplatAsset, list[tuple[str, str]]]:
    """The asset in ``path`` and the format's own ``describe`` rows (one read, isolated together)."""
    entry = by_name(format_name)
    asset = load(path, format=entry.name)
    describe = getattr(entry.load_module(), "describe", None)
    return asset, [] if describe is None else list(describe(path).items())


def run(args: argparse.Namespace) -> int:
    entry = by_name(args.format) if args.format else detect_for_reading(args.file)
    asset, described = contain(entry.name, args.file, read_and_describe, args.file, entry.name)
    rows = [("file", str(args.file)), ("format", f"{entry.name}: {entry.description}")]
    rows += described
    rows += summarize(asset)
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    return 0
