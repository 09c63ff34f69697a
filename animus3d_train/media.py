"""Pictures a run writes: preview animations (GIF, or MP4 with imageio-ffmpeg) of rendered
videos, labelled rows of views, and a PNG of the loss curves."""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from animus3d_io.atomic import write_atomically
from animus3d_io.errors import MissingDependencyError

VIDEO_SUFFIXES = (".gif", ".mp4")
"""Animation files :func:`write_animation` writes (``.mp4`` only with imageio-ffmpeg installed)."""

LABEL_HEIGHT = 16
"""Pixels of the text strip :func:`label_rows` draws above each row."""

LOG_SCALE_KEYS = ("loss", "loss_msd", "loss_arap", "loss_tv", "grad_norm")
"""Loss-curve panels drawn on a log y axis (when every value is positive); the recovery error
stays linear, against its no-motion baseline."""

CURVE_LABELS = {
    "loss": "total loss",
    "loss_msd": "MSD surrogate ½‖g‖²",
    "loss_tv": "TV-3D",
    "loss_arap": "ARAP",
    "grad_norm": "‖w(t)(ε_dyn − ε_static)‖",
    "t": "timestep t",
    "recovery_error": "recovery error\n(unit box)",
}
"""Y-axis labels of the loss-curve panels, by log key."""


def to_uint8(frames: Any) -> np.ndarray:
    """``[T, H, W, 3]`` floats in [0, 1] (numpy or torch) → uint8 (values outside are clipped for display)."""
    a = frames.detach().cpu().numpy() if hasattr(frames, "detach") else np.asarray(frames)
    if a.dtype == np.uint8:
        return a
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def tile_views(videos: Any) -> np.ndarray:
    """``[B, T, H, W, 3]`` → ``[T, H, B·W, 3]``: the B views side by side."""
    a = videos.detach().cpu().numpy() if hasattr(videos, "detach") else np.asarray(videos)
    b, t, h, w, c = a.shape
    return a.transpose(1, 2, 0, 3, 4).reshape(t, h, b * w, c)


def _font(size: int) -> Any:
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError, ImportError):  # Pillow < 10.1 or no FreeType: the fixed bitmap font
        return ImageFont.load_default()


def label_rows(rows: Sequence[tuple[str, Any]], height: int = LABEL_HEIGHT) -> np.ndarray:
    """Stack rows of frames vertically, each under a strip with its label drawn in black on white.

    Args:
        rows: ``(label, frames [T, H, W_i, 3])`` pairs with the same T; floats in [0, 1] or uint8.
            Narrower rows are padded white on the right to the widest.
        height: pixels of each label strip (0 = no labels).

    Returns:
        ``[T, Σ(height + H_i), max W_i, 3]`` uint8.
    """
    from PIL import Image, ImageDraw

    if not rows:
        raise ValueError("label_rows: no rows")
    data = [(label, to_uint8(frames)) for label, frames in rows]
    counts = {d.shape[0] for _, d in data}
    if len(counts) != 1:
        raise ValueError(f"label_rows: rows have different frame counts {sorted(counts)}")
    width = max(d.shape[2] for _, d in data)
    font = _font(max(height - 4, 8))
    parts = []
    for label, d in data:
        t, h, w, _ = d.shape
        if height > 0:
            strip = Image.new("RGB", (width, height), "white")
            ImageDraw.Draw(strip).text((4, 1), label, fill=(0, 0, 0), font=font)
            parts.append(np.broadcast_to(np.asarray(strip)[None], (t, height, width, 3)))
        if w < width:
            d = np.concatenate([d, np.full((t, h, width - w, 3), 255, np.uint8)], axis=2)
        parts.append(d)
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def write_gif(frames: Any, path: Path, fps: float = 8.0, scale: int = 1) -> Path:
    """Write ``[T, H, W, 3]`` frames (floats in [0, 1] or uint8) as a looping GIF (PIL).

    Args:
        frames: the frames.
        path: the ``.gif`` to write (its folder is created).
        fps: playback rate; GIF delays are whole centiseconds, so it is rounded to 1/100 s (at
            least 2/100 s, the shortest delay browsers honour).
        scale: each pixel enlarged ``scale``× (nearest neighbour).
    """
    from PIL import Image

    data = to_uint8(frames)
    if scale > 1:
        data = data.repeat(scale, axis=1).repeat(scale, axis=2)
    images = [Image.fromarray(f) for f in data]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    duration = max(int(round(100.0 / fps)), 2) * 10
    write_atomically(
        path,
        lambda tmp: images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=False
        ),
    )
    return path


def mp4_available() -> bool:
    """True when imageio-ffmpeg (with imageio) is installed, so ``.mp4`` previews can be written."""
    return importlib.util.find_spec("imageio_ffmpeg") is not None and importlib.util.find_spec("imageio") is not None


def write_mp4(frames: Any, path: Path, fps: float = 8.0) -> Path:
    """Write ``[T, H, W, 3]`` frames as an H.264 MP4 through imageio-ffmpeg.

    Raises:
        MissingDependencyError: imageio-ffmpeg is not installed (the message suggests ``.gif``).
    """
    if not mp4_available():
        raise MissingDependencyError(
            f"{path}: writing .mp4 needs imageio-ffmpeg, which is not installed; "
            "write a .gif instead (-o preview.gif) or `pip install imageio imageio-ffmpeg`"
        )
    import imageio.v2 as imageio  # pragma: no cover - only where imageio-ffmpeg is installed

    data = to_uint8(frames)  # pragma: no cover
    h, w = data.shape[1:3]  # pragma: no cover
    data = np.pad(data, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")  # pragma: no cover - even sizes
    path = Path(path)  # pragma: no cover
    path.parent.mkdir(parents=True, exist_ok=True)  # pragma: no cover
    imageio.mimwrite(path, list(data), fps=fps, macro_block_size=1)  # pragma: no cover
    return path  # pragma: no cover


def write_animation(frames: Any, path: Path, fps: float = 8.0) -> Path:
    """Write frames as ``.gif`` or ``.mp4``, chosen by the suffix of ``path``.

    Raises:
        ValueError: another suffix.
        MissingDependencyError: ``.mp4`` without imageio-ffmpeg.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return write_gif(frames, path, fps=fps)
    if suffix == ".mp4":
        return write_mp4(frames, path, fps=fps)
    raise ValueError(f"{path}: preview suffix {suffix!r}: use one of {', '.join(VIDEO_SUFFIXES)}")


def _series(records: Sequence[dict[str, Any]], keys: Sequence[str] | None) -> dict[str, list[tuple[int, float]]]:
    if keys is None:
        keys = [
            k
            for k in ("loss_msd", "loss_arap", "loss_tv", "grad_norm", "t", "recovery_error")
            if any(k in r for r in records)
        ]
    series = {k: [(int(r["step"]), float(r[k])) for r in records if k in r] for k in keys}
    # a term that is zero throughout (its weight is 0) says nothing; leave its panel out
    return {k: v for k, v in series.items() if any(y != 0.0 for _, y in v) or k == "recovery_error"}


def plot_loss_curves(
    records: Sequence[dict[str, Any]],
    path: Path,
    keys: Sequence[str] | None = None,
    baseline: float | None = None,
    title: str | None = None,
    notes: dict[str, str] | None = None,
) -> tuple[Path, str]:
    """A PNG of the logged terms against the step, one panel per term.

    Uses matplotlib when installed (labelled axes; log y for positive losses and norms; the
    recovery panel with the no-motion ``baseline`` as a dashed line), else simple PIL polylines.

    Args:
        records: stage-2 log records (``step`` plus the terms).
        path: the PNG to write.
        keys: the terms to draw; None = those logged among ``loss_msd``, ``loss_arap``,
            ``loss_tv``, ``grad_norm``, ``t`` and ``recovery_error`` that are not all zero.
        baseline: the recovery error of no motion (drawn on the recovery panel).
        title: a figure title.
        notes: a short note per term, shown under its axis label (e.g. ``"weight 0: monitor only"``).

    Returns:
        ``(path, backend)`` with backend ``"matplotlib"`` or ``"PIL (matplotlib not installed)"``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    series = _series(records, keys)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return _plot_pil(series, path), "PIL (matplotlib not installed)"
    from matplotlib.ticker import NullFormatter

    n = max(len(series), 1)
    cols = 2 if n > 3 else 1
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 2.1 * rows), sharex=True, squeeze=False)
    flat = list(axes.T.reshape(-1))  # column by column
    notes = dict(notes or {})
    for ax, (name, pts) in zip(flat, series.items()):
        if pts:
            xs, ys = zip(*pts)
            label = "MSD result" if name == "recovery_error" else name
            ax.plot(xs, ys, lw=1.2, color="tab:red" if name == "recovery_error" else "tab:blue", label=label)
            if name in LOG_SCALE_KEYS and min(ys) > 0:
                ax.set_yscale("log")
                ax.yaxis.set_minor_formatter(NullFormatter())
        if name == "recovery_error" and baseline is not None:
            ax.axhline(baseline, ls="--", color="gray", lw=1, label=f"no motion ({baseline:.3g})")
            ax.set_ylim(bottom=0)
            ax.legend(fontsize=7, loc="upper right")
        ylabel = CURVE_LABELS.get(name, name)
        ax.set_ylabel(f"{ylabel}\n({notes[name]})" if name in notes else ylabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3, which="both")
    used = flat[: len(series)]
    for ax in flat[len(series) :]:
        ax.set_visible(False)
    for c in range(cols):  # the x label under the lowest visible panel of each column
        column = [ax for ax in used if ax in list(axes[:, c])]
        if column:
            column[-1].set_xlabel("MSD step", fontsize=8)
            column[-1].xaxis.set_tick_params(labelbottom=True)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    write_atomically(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path, "matplotlib"


def _plot_pil(series: dict[str, list[tuple[int, float]]], path: Path) -> Path:
    from PIL import Image, ImageDraw

    w, h_panel = 600, 120
    img = Image.new("RGB", (w, h_panel * max(len(series), 1)), "white")
    draw = ImageDraw.Draw(img)
    for i, (name, pts) in enumerate(series.items()):
        top = i * h_panel
        draw.rectangle([40, top + 10, w - 10, top + h_panel - 20], outline="gray")
        draw.text((2, top + 2), f"{name} (linear y) against step", fill="black")
        if len(pts) >= 2:
            xs = np.array([p[0] for p in pts], float)
            ys = np.array([p[1] for p in pts], float)
            x0, x1 = xs.min(), max(xs.max(), xs.min() + 1)
            y0, y1 = ys.min(), max(ys.max(), ys.min() + 1e-12)
            draw.text((2, top + 14), f"{y1:.3g}", fill="gray")
            draw.text((2, top + h_panel - 30), f"{y0:.3g}", fill="gray")
            px = 40 + (xs - x0) / (x1 - x0) * (w - 50)
            py = top + h_panel - 20 - (ys - y0) / (y1 - y0) * (h_panel - 30)
            draw.line(list(zip(px.tolist(), py.tolist())), fill="blue", width=1)
    write_atomically(path, lambda tmp: img.save(tmp, format="PNG"))
    return path
