"""Score distillation: MSD (the paper's method), SDS (the baseline) and DDIM inversion.

:func:`compute_guidance` dispatches on ``GuidanceConfig.static_branch``: ``"lora"`` / ``"text"``
give MSD, ``"none"`` gives SDS.
"""

from __future__ import annotations

import torch

from ..config import GuidanceConfig
from ..priors.base import VideoPrior
from .common import GuidanceOutput, surrogate_loss, timestep_at, weight
from .ddim_inversion import InversionResult, ddim_denoise, ddim_invert, ddim_invert_many, predict_x0, timestep_grid
from .msd import msd_guidance
from .sds import sds_guidance


def compute_guidance(
    prior: VideoPrior,
    config: GuidanceConfig,
    latents_dynamic: torch.Tensor,
    latents_static: torch.Tensor | None,
    t: int,
    cameras: object,
    generator: torch.Generator,
) -> GuidanceOutput:
    """MSD when ``config.static_branch`` is ``"lora"`` or ``"text"``, SDS when ``"none"``.

    Args:
        prior: the video prior.
        config: the guidance switches.
        latents_dynamic: ``[B, C, T, h, w]`` latents of the animated render (with grad).
        latents_static: ``[B, C, T, h, w]`` latents of the canonical render (MSD only).
        t: timestep.
        cameras: the renders' cameras.
        generator: the run's generator.
    """
    if config.static_branch == "none":
        return sds_guidance(prior, config, latents_dynamic, t, cameras, generator)
    if latents_static is None:
        raise ValueError("MSD needs the latents of the static render (latents_static is None)")
    return msd_guidance(prior, config, latents_dynamic, latents_static, t, cameras, generator)


__all__ = [
    "GuidanceOutput",
    "InversionResult",
    "compute_guidance",
    "ddim_denoise",
    "ddim_invert",
    "ddim_invert_many",
    "msd_guidance",
    "predict_x0",
    "sds_guidance",
    "surrogate_loss",
    "timestep_at",
    "timestep_grid",
    "weight",
]
