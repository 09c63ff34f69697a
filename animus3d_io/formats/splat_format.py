"""antimatter15 ``.splat`` files: a headerless array of 32-byte records, one per splat.

========  ==========  ==================================================================
bytes     type        value
========  ==========  ==================================================================
0..11     3 × f32 LE  position x, y, z
12..23    3 × f32 LE  linear scale σ (not log)
24..27    4 × u8      colour R, G, B = ``clamp(0.5 + SH_C0 · DC) · 255``, alpha ``α · 255``
28..31    4 × u8      rotation w, x, y, z as ``q · 128 + 128`` (a unit quaternion; read back
                      as ``(b − 128) / 128``, then normalised)
========  ==========  ==================================================================

There is no header, so no magic: the format is chosen by the ``.splat`` suffix, and a file whose size
is not a multiple of 32 is refused. The format records no frame; it is the COLMAP/3DGS one (``RDF``),
as in the PLY files the first ``.splat`` converters read, and splat-transform treats it the same way.
There is no SH beyond DC, no extras and no motion: writing says what of the asset is lost in one
warning (or refuses with ``on_loss="error"``), including colours outside 0..1, which are clamped.
See ``docs/formats/splat.md``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..activations import SH_C0
from ..asset import Metadata, SplatAsset
from ..atomic import Stage
from ..errors import FormatError, Problem
from ..frame import CoordinateFrame, as_frame
from ..splats import Splats
from ..transforms import convert_frame
from .hashing import source_record_later
from .losses import Losses
from .splat_options import SplatReadOptions, SplatWriteOptions
from .value_checks import check_values

__all__ = ["RECORD", "WRITTEN_FRAME", "decode", "encode", "read", "validate_file", "write"]

RECORD = np.dtype([("position", "<f4", (3,)), ("scale", "<f4", (3,)), ("rgba", "u1", (4,)), ("rotation", "u1", (4,))])
"""One ``.splat`` record (32 bytes)."""
WRITTEN_FRAME = "RDF"
"""The frame :func:`write` puts the data in by default, and the one :func:`read` assumes."""
ERROR_BOUNDS = {
    "position": 0.0,
    "scale": 0.0,
    "opacity": 0.5 / 255.0,
    "color": 0.5 / 255.0,
    "dc": 0.5 / (255.0 * SH_C0),
    "rotation": 2.0 * math.asin(1.0 / 128.0),
}
"""The largest decoding error of each attribute (``docs/formats/splat.md``): positions and σ are float32,
exact; α and the colour ``0.5 + SH_C0·DC`` (inside 0..1) are off by half a step of 1/255; a rotation by at
most 2·asin(1/128) = 0.0156 rad, since each of the four bytes is off by at most 0.5/128, so the quaternion
by 1/128 before it is normalised."""


def _round(x: np.ndarray) -> np.ndarray:
    """To the nearest integer, halves away from zero (float64)."""
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


# ----------------------------------------------------------------------------------------------- read
def _records(path: Path) -> np.ndarray:
    size = path.stat().st_size
    if size == 0:
        raise FormatError("the file is empty (0 bytes), so it holds no splats", path=path)
    if size % RECORD.itemsize:
        raise FormatError(
            f"its size, {size} bytes, is not a multiple of {RECORD.itemsize} (one .splat record): "
            f"{size // RECORD.itemsize} whole record(s) and {size % RECORD.itemsize} byte(s) more; the file is "
            "truncated or not a .splat",
            path=path,
        )
    return np.fromfile(path, RECORD)


def decode(records: np.ndarray, path: Path | None = None) -> Splats:
    """The splats of ``[N]`` records of :data:`RECORD`.

    Raises:
        FormatError: a non-finite position, a negative or non-finite scale, or a rotation of four
            bytes 128 (a zero quaternion); located by row.
    """
    means = np.ascontiguousarray(records["position"])
    check_values(means, "finite", path=path, element=None, attribute="position")
    scales = np.ascontiguousarray(records["scale"])
    check_values(scales, "scale", path=path, element=None, attribute="scale")
    raw_q = (records["rotation"].astype(np.float64) - 128.0) / 128.0
    check_values(raw_q, "quat", path=path, element=None, attribute="rotation")
    rgba = records["rgba"].astype(np.float64) / 255.0
    dc = (rgba[:, :3] - 0.5) / SH_C0
    return Splats(
        means=means,
        quats=(raw_q / np.linalg.norm(raw_q, axis=1, keepdims=True)).astype(np.float32),
        scales=scales,
        opacities=rgba[:, 3].astype(np.float32),
        sh=dc[:, None, :].astype(np.float32),
    )


def read(path: str | Path, *, assume_frame: CoordinateFrame | str | None = None) -> SplatAsset:
    """Read a ``.splat`` file as a static :class:`SplatAsset` (SH degree 0).

    Args:
        path: the file.
        assume_frame: the frame the data is in (a label: no value moves); None: ``RDF``.

    Raises:
        OptionError: ``assume_frame`` is not a frame code.
        FormatError: an empty file, a size that is not a multiple of 32, or a bad value (located by row).
    """
    path = Path(path)
    opts = SplatReadOptions.parse({"assume_frame": assume_frame}, path=path)
    records = _records(path)
    record = source_record_later(path)  # hashed in a thread while the records are decoded
    splats = decode(records, path)
    provenance = {**record.result(), "format": "splat"}
    frame = opts.assume_frame or as_frame(WRITTEN_FRAME)
    return SplatAsset(splats, None, Metadata(name=path.stem, frame=frame, provenance=provenance))


def validate_file(path: str | Path) -> list[Problem]:
    """The size check of a ``.splat`` file (its values are checked when it is read)."""
    path = Path(path)
    try:
        _records(path)
    except FormatError as exc:
        return [Problem("splat", None, None, exc.reason)]
    return []


# ---------------------------------------------------------------------------------------------- write
def encode(splats: Splats, losses: Losses) -> np.ndarray:
    """``[N]`` records of :data:`RECORD` for ``splats`` (in the file's frame); clamped colours go to ``losses``."""
    n = splats.count
    out = np.zeros(n, RECORD)
    out["position"] = splats.means
    out["scale"] = splats.scales
    rgb = _round((0.5 + SH_C0 * splats.sh[:, 0, :].astype(np.float64)) * 255.0)
    losses.add_clamped((rgb < 0) | (rgb > 255), "colour", "0..1 (0.5 + SH_C0·DC, u8)")
    out["rgba"][:, :3] = np.clip(rgb, 0, 255)
    out["rgba"][:, 3] = np.clip(_round(splats.opacities.astype(np.float64) * 255.0), 0, 255)
    q = splats.quats.astype(np.float64)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    largest = q[np.arange(n), np.argmax(np.abs(q), axis=1)]
    q *= np.where(largest > 0, -1.0, 1.0)[:, None]  # −q is the same rotation; +1 (byte 256) never occurs
    out["rotation"] = np.clip(_round(q * 128.0 + 128.0), 0, 255)
    return out


def _losses(asset: SplatAsset, losses: Losses) -> None:
    s, md = asset.splats, asset.metadata
    if s.sh_degree > 0:
        k = s.sh.shape[1]
        losses.add(
            f"SH degree {s.sh_degree} → 0: the {3 * (k - 1)} coefficients per splat above DC (.splat stores one "
            "RGB colour), so view-dependent colour"
        )
    if asset.motion is not None:
        losses.add(
            f"the motion ({asset.motion.kind}): a .splat file holds one frame, so only the canonical splats are "
            "written (save to a folder, format 'ply-sequence', or to .usdc/.glb to keep it)"
        )
    if s.extras:
        losses.add(f"the per-splat extras {sorted(s.extras)}")
    if md.color_space != "srgb_rec709_display":
        losses.add(f"metadata color_space {md.color_space!r} (.splat colours are read as 'srgb_rec709_display')")
    if md.meters_per_unit != 1.0:
        losses.add(f"metadata meters_per_unit {md.meters_per_unit:g} (the values stay in the asset's units)")


def write(asset: SplatAsset, path: Path, stage: Stage, **options: Any) -> None:
    """Write an asset's canonical splats as one ``.splat`` file (the registry's writer entry point).

    Args:
        asset: the asset, in any frame.
        path: the final path; the bytes go to ``stage.reserve(path)``.
        stage: the save's :class:`~animus3d_io.atomic.Stage`.
        **options: see :class:`~animus3d_io.formats.splat_options.SplatWriteOptions` (``frame``, ``on_loss``).

    Raises:
        OptionError: an unknown option or a value that does not fit.
        FormatError: no splats (an empty file is no .splat), or ``on_loss="error"`` and something would be lost.
    """
    path = Path(path)
    opts = SplatWriteOptions.parse(options, path=path)
    if asset.count == 0:
        raise FormatError("a .splat file cannot hold 0 splats: an empty file is refused by its readers", path=path)
    losses = Losses(path, opts.on_loss, ".splat file")
    _losses(asset, losses)
    if opts.frame == "asset" and asset.metadata.frame.code != WRITTEN_FRAME:
        losses.add(
            f"metadata frame {asset.metadata.frame.code} (a .splat records none: readers assume {WRITTEN_FRAME}; "
            f"frame={WRITTEN_FRAME}, the default, turns the data into it)"
        )
    dc_only = asset.replace(motion=None, splats=asset.splats.replace(sh=asset.splats.sh[:, :1], extras={}))
    if opts.frame == WRITTEN_FRAME:
        dc_only = convert_frame(dc_only, WRITTEN_FRAME)  # DC does not turn: colour is kept exactly
    records = encode(dc_only.splats, losses)
    losses.report(stacklevel=4)
    with open(stage.reserve(path), "wb") as fh:
        fh.write(records.tobytes())
