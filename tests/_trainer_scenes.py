"""Tiny scenes and configs shared by the trainer tests (a few hundred splats, 32² renders)."""

from __future__ import annotations

import numpy as np

from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.field import GridConfig, MLPConfig, MotionFieldConfig
from animus3d_io.splats import Splats
from animus3d_train.config import (
    GuidanceConfig,
    OptimConfig,
    RegularizerConfig,
    RunConfig,
    TrainConfig,
)


def post_and_arm(n: int = 300, seed: int = 0) -> SplatAsset:
    """A vertical post (RDF: up is −y) with an arm at the top, coloured by part and height."""
    rng = np.random.default_rng(seed)
    n1 = n * 2 // 3
    n2 = n - n1
    post = np.c_[rng.normal(0, 0.05, n1), rng.uniform(-0.5, 0.5, n1), rng.normal(0, 0.05, n1)]
    arm = np.c_[rng.uniform(0, 0.45, n2), -0.45 + rng.normal(0, 0.04, n2), rng.normal(0, 0.04, n2)]
    means = np.r_[post, arm]
    col = np.r_[np.tile([0.8, 0.2, 0.2], (n1, 1)), np.tile([0.2, 0.3, 0.9], (n2, 1))]
    col[:n1, 1] += (means[:n1, 1] + 0.5) * 0.6
    sh = ((col - 0.5) / 0.28209479177387814)[:, None, :]
    quats = np.tile([1.0, 0, 0, 0], (n, 1))
    splats = Splats(means=means, quats=quats, scales=np.full((n, 3), 0.05), opacities=np.full(n, 0.8), sh=sh)
    return SplatAsset(splats, metadata=Metadata(name="post", frame="RDF"))


def tiny_config(iters: int = 100, motion: str = "translate", **train: object) -> RunConfig:
    """A run that takes seconds on one CPU core: T=4 frames at 32², a 8³×4 field."""
    tc = dict(
        iters=iters, adapter_iters=40, frames=4, resolution=32, checkpoint_every=0, preview_every=0, seed=0, threads=1
    )
    tc.update(train)
    return RunConfig(
        train=TrainConfig(**tc),
        guidance=GuidanceConfig(prompt="a sliding post", cfg_scale=1.0),
        regularizers=RegularizerConfig(tv_weight=0.0, arap_weight=0.0, arap_subset=128),
        optim=OptimConfig(grid_lr=1e-2, mlp_lr=1e-3),
        field=MotionFieldConfig(
            grid=GridConfig(resolution=(8, 8, 8, 4), multires=(1,), features=8),
            mlp=MLPConfig(trunk_width=32, head_width=32),
        ),
        prior_options={"motion": motion},
    )
