"""``animus3d demo [-o DIR]``: animate the bundled figure on the CPU in about a minute.

The prior is the reference prior: an exact Gaussian denoiser for testing, NOT a video model. It
knows a ground-truth motion (a sway: the figure turns about its vertical axis, more the higher a
splat sits), so the demo can print how close MSD got. Writes USD, GLB and a PLY sequence through
animus3d_io, a preview GIF (result beside ground truth), and a PNG of the loss curves.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

import animus3d_io
from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.field import GridConfig, MLPConfig, MotionFieldConfig

from ..config import GuidanceConfig, OptimConfig, RegularizerConfig, RunConfig, TrainConfig
from ..media import plot_loss_curves, tile_views, write_gif
from ..priors.reference import REFERENCE_NOTICE

DEMO_PROMPT = "a figure swaying its head from side to side"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``[-o DIR] [--iters N] [--motion NAME]``."""
    parser.add_argument("-o", "--output", type=Path, default=Path("animus3d_demo"), help="output folder")
    parser.add_argument(
        "--iters", type=int, default=100, help="MSD iterations (default 100, about a minute on a free CPU)"
    )
    parser.add_argument("--motion", default="sway", help="ground-truth motion: sway, translate or hop")
    parser.add_argument("--device", default="cpu")


def demo_config(iters: int, motion: str, device: str) -> RunConfig:
    """A small, fast configuration (the paper's: 16 frames at 256² for 5k steps on a GPU)."""
    return RunConfig(
        train=TrainConfig(
            iters=iters,
            adapter_iters=40,
            frames=6,
            resolution=32,
            checkpoint_every=max(iters // 2, 1),
            preview_every=max(iters // 2, 1),
            seed=0,
            device=device,
        ),
        guidance=GuidanceConfig(prompt=DEMO_PROMPT, cfg_scale=1.0),
        regularizers=RegularizerConfig(tv_weight=0.0, arap_weight=0.2, arap_neighbours=8, arap_subset=512),
        optim=OptimConfig(grid_lr=3e-2, mlp_lr=3e-3),
        field=MotionFieldConfig(
            grid=GridConfig(resolution=(16, 16, 16, 8), multires=(1,), features=8),
            mlp=MLPConfig(trunk_width=32, head_width=32),
        ),
        prior="reference",
        prior_options={"motion": motion, "amplitude": 1.0},
    )


def load_sample() -> SplatAsset:
    """The bundled figure (``figure.ply`` if present, else generated)."""
    from animus3d_io.samples import figure_splats, sample_path

    try:
        return animus3d_io.load(sample_path("figure.ply"))
    except FileNotFoundError:
        return SplatAsset(figure_splats(), metadata=Metadata(name="figure", frame="RDF"))


def run(args: argparse.Namespace) -> int:
    """Train, write every format, the previews and the curves, and say what happened."""
    from ..trainer import Trainer, deform, save_outputs

    start = time.perf_counter()
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    print(f"animus3d demo: {REFERENCE_NOTICE}.")
    print("  It knows the right answer (a ground-truth motion), so this demo checks the machinery: renderer,")
    print("  MSD guidance with DDIM-inversion noise, regularisers, optimiser and export. It is not text-to-motion.")
    asset = load_sample()
    config = demo_config(args.iters, args.motion, args.device)
    trainer = Trainer(config, asset, out / "run", quiet=getattr(args, "quiet", False))
    print(
        f"  input: bundled figure, {asset.count} splats; {config.train.frames} frames at "
        f"{config.train.resolution}², {config.train.iters} MSD steps (+{config.train.adapter_iters} stage-1 steps)"
    )
    result = trainer.run()
    stems = {
        "USD": out / "figure_animated.usdc",
        "GLB": out / "figure_animated.glb",
        "PLY sequence": out / "figure_animated_frames",
    }
    written, failures = save_outputs(result.asset, list(stems.values()), config)
    # preview: result (2 views) above ground truth (2 views)
    with torch.no_grad():
        mine = trainer.render_video(deform(trainer.field, trainer.canonical, trainer.times), trainer.eval_cameras)
        truth = trainer.render_video(trainer.prior._moving, trainer.eval_cameras)
    frames = np.concatenate([tile_views(mine), tile_views(truth)], axis=1)
    gif = write_gif(frames, out / "preview.gif", fps=config.train.fps, scale=3)
    curves, backend = plot_loss_curves(
        result.records and [r for r in result.records if r["stage"] == 2], out / "loss_curves.png"
    )
    rec = result.recovery
    print(f"  trained in {result.seconds:.1f} s")
    print(
        f"  recovery error vs ground truth: {rec['error']:.4f} unit-box units (no motion: {rec['baseline']:.4f}); "
        f"relative {rec['relative']:.3f}"
    )
    for name, p in stems.items():
        status = f"FAILED: {failures[str(p)]}" if str(p) in failures else "ok"
        print(f"  {name:13s} {p}  {status}")
    print(f"  preview       {gif}  (top: result, bottom: ground truth)")
    print(f"  loss curves   {curves}  (drawn with {backend})")
    print(f"  run folder    {result.run_dir}  (log.jsonl, previews/, checkpoints/, config.json)")
    print(f"  total {time.perf_counter() - start:.1f} s")
    return 1 if failures else 0
