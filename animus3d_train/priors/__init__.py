"""Video priors behind one interface: ModelScope text-to-video (``modelscope``, the paper's model;
imported on use, it needs diffusers and peft) and the exact Gaussian reference prior (tests, demo)."""

from __future__ import annotations

from .base import PriorCondition, VideoPrior, apply_cfg, ddim_alphas_cumprod
from .motions import MOTIONS, motion_by_name, motion_offsets, up_vector
from .reference import REFERENCE_NOTICE, FixedGaussianPrior, GaussianVideoPrior, ReferencePrior, gaussian_eps

__all__ = [
    "FixedGaussianPrior",
    "GaussianVideoPrior",
    "MOTIONS",
    "PriorCondition",
    "REFERENCE_NOTICE",
    "ReferencePrior",
    "VideoPrior",
    "apply_cfg",
    "ddim_alphas_cumprod",
    "gaussian_eps",
    "motion_by_name",
    "motion_offsets",
    "up_vector",
]
