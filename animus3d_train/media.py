"""Pictures a run writes: preview GIFs of rendered videos and a PNG of the loss curves."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def to_uint8(frames: Any) -> np.ndarray:
    """``[T, H, W, 3]`` floats in [0, 1] (numpy or torch) → uint8 (values outside are clipped for display)."""
    a = frames.detach().cpu().numpy() if hasattr(frames, "detach") else np.asarray(frames)
    return (np.clip(a, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def tile_views(videos: Any) -> np.ndarray:
    """``[B, T, H, W, 3]`` → ``[T, H, B·W, 3]``: the B views side by side."""
    a = videos.detach().cpu().numpy() if hasattr(videos, "detach") else np.asarray(videos)
    b, t, h, w, c = a.shape
    return a.transpose(1, 2, 0, 3, 4).reshape(t, h, b * w, c)


def write_gif(frames: Any, path: Path, fps: float = 8.0, scale: int = 1) -> Path:
    """Write ``[T, H, W, 3]`` frames in [0, 1] as a looping GIF (PIL), each pixel ``scale``× enlarged."""
    from PIL import Image

    data = to_uint8(frames)
    if scale > 1:
        data = data.repeat(scale, axis=1).repeat(scale, axis=2)
    images = [Image.fromarray(f) for f in data]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    duration = max(int(round(1000.0 / fps)), 20)
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=False)
    return path


def plot_loss_curves(
    records: Sequence[dict[str, Any]], path: Path, keys: Sequence[str] | None = None
) -> tuple[Path, str]:
    """A PNG of the logged loss terms against the step, one panel per term.

    Uses matplotlib when installed, else draws simple polylines with PIL.

    Returns:
        ``(path, backend)`` with backend ``"matplotlib"`` or ``"pil"``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if keys is None:
        keys = [
            k
            for k in ("loss", "loss_msd", "loss_tv", "loss_arap", "grad_norm", "recovery_error")
            if any(k in r for r in records)
        ]
    series = {k: [(r["step"], float(r[k])) for r in records if k in r] for k in keys}
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return _plot_pil(series, path), "pil"
    fig, axes = plt.subplots(len(series), 1, figsize=(6, 1.8 * max(len(series), 1)), sharex=True, squeeze=False)
    for ax, (name, pts) in zip(axes[:, 0], series.items()):
        if pts:
            xs, ys = zip(*pts)
            ax.plot(xs, ys, lw=1)
        ax.set_ylabel(name, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("step")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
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
        draw.text((2, top + 2), name, fill="black")
        if len(pts) >= 2:
            xs = np.array([p[0] for p in pts], float)
            ys = np.array([p[1] for p in pts], float)
            x0, x1 = xs.min(), max(xs.max(), xs.min() + 1)
            y0, y1 = ys.min(), max(ys.max(), ys.min() + 1e-12)
            px = 40 + (xs - x0) / (x1 - x0) * (w - 50)
            py = top + h_panel - 20 - (ys - y0) / (y1 - y0) * (h_panel - 30)
            draw.line(list(zip(px.tolist(), py.tolist())), fill="blue", width=1)
    img.save(path)
    return path
