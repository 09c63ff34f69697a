"""Score Distillation Sampling, the baseline (the paper's Eq. 2; ``static_branch="none"``).

``∇_φ L_SDS = E_{t,ε}[ w(t) (ε_θ^ω(x_t, t, c) − ε) ∂x/∂φ ]`` with CFG scale ω. With
``noise="random"`` (classic SDS) x_t = √ᾱ x + √(1 − ᾱ) ε for a fresh ε; with
``noise="inversion"`` x_t comes from DDIM inversion and ε is the noise it implies,
``(x_t − √ᾱ x)/√(1 − ᾱ)`` (SDI's variant, the paper's "SDS + faithful noise" ablation).
"""

from __future__ import annotations

import torch

from ..config import GuidanceConfig
from ..priors.base import PriorCondition, VideoPrior
from .common import GuidanceOutput, add_noise, random_noise, surrogate_loss, timesteps_tensor, weight
from .ddim_inversion import ddim_invert


def sds_guidance(
    prior: VideoPrior,
    config: GuidanceConfig,
    latents: torch.Tensor,
    t: int,
    cameras: object,
    generator: torch.Generator,
) -> GuidanceOutput:
    """The SDS loss on the rendered latents.

    Args:
        prior: the video prior.
        config: guidance switches (``noise``, ``cfg_scale``, schedule).
        latents: ``[B, C, T, h, w]`` latents of the animated render (with grad).
        t: timestep.
        cameras: the render's cameras (passed to the prior in the condition).
        generator: draws the noise when ``noise="random"``.

    Returns:
        :class:`GuidanceOutput`; ``loss.backward()`` puts ``w(t)(ε_θ − ε)/B`` on the latents.
    """
    cond = PriorCondition(config.prompt, config.cfg_scale, "dynamic", cameras=cameras)
    acp = prior.alphas_cumprod
    with torch.no_grad():
        if config.noise == "inversion":
            inv_cond = PriorCondition(config.prompt, config.inversion_cfg_scale, "dynamic", cameras=cameras)
            inv = ddim_invert(prior, latents, t, inv_cond, config.inversion_steps_at(t))
            x_t, noise = inv.latents, inv.noise
        else:
            noise = random_noise(latents, generator)
            x_t = add_noise(latents.detach(), noise, acp, t)
        eps = prior.eps(x_t, timesteps_tensor(t, x_t.shape[0], x_t.device), cond)
        w = weight(config, acp, t)
        grad = w * (eps - noise)
    loss = surrogate_loss(latents, grad)
    return GuidanceOutput(
        loss=loss,
        grad=grad,
        grad_norm=float(grad.norm()),
        t=int(t),
        weight=w,
        terms={"eps_dynamic_norm": float(eps.norm()), "noise_norm": float(noise.norm())},
    )
