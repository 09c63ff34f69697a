"""Motion Score Distillation (the paper's §4.1, Eq. 5):

    ∇_φ L_MSD = E_t[ w(t) (ε_dynamic(x^d_t, t, c) − ε_static(x^s_t, t, c')) ∂x^d/∂φ ]

x^d is the latent of the video rendered with the motion field φ, x^s the latent of the static
(canonical) render from the same camera. x^d_t and x^s_t come from DDIM inversion of x^d and x^s
(``noise="inversion"``, the paper's faithful noise) or from one shared random ε
(``noise="random"``, the ablation).

Derivation of why the difference is a motion step. Write each ε-prediction as the score of its
noised distribution, ``ε(x_t) = −√(1 − ᾱ_t) ∇ log p_t(x_t)``. SDS follows
``ε_θ(x_t) − ε``; its second term is the noise actually added, i.e. SDS drags the sample
towards the target distribution D_t from wherever it is, so everything about the sample that the
model dislikes (appearance included) pushes on the only free parameters, the motion. MSD instead
subtracts the score of the *source* distribution D_s of static videos of this very object:

    ε_dynamic(x^d_t) − ε_static(x^s_t) ≈ −√(1 − ᾱ_t) [∇ log p^dyn_t(x^d_t) − ∇ log p^static_t(x^s_t)]

Whatever both distributions agree on (the object's look, the model's bias about colours and
backgrounds) appears in both scores and cancels; what is left is the difference between
"moving object" and "static object", a transport step from D_s towards D_t. With faithful
(inverted) noise, x^s_t is the point of the static ODE trajectory through x^s, where the static
score is ≈ 0 if D_s models the canonical renders well (that is what stage 1 fits); at x^d the
dynamic score points from the current motion towards a likelier one.

Gradient descent on the surrogate ``½‖z − sg(z − g)‖²`` moves z along −g (see
:func:`~animus3d_train.guidance.common.surrogate_loss`), i.e. *against* ε_dynamic − ε_static: the
rendered video moves towards lower dynamic noise prediction, which for the exact Gaussian
denoiser is exactly towards the target video (tests/test_guidance.py checks it analytically).
"""

from __future__ import annotations

import dataclasses

import torch

from ..config import GuidanceConfig
from ..priors.base import PriorCondition, VideoPrior
from .common import GuidanceOutput, add_noise, random_noise, surrogate_loss, timesteps_tensor, weight
from .ddim_inversion import ddim_invert_many


def conditions(config: GuidanceConfig, cameras: object = None) -> tuple[PriorCondition, PriorCondition]:
    """The dynamic condition (c, ω) and the static one (c', ω, LoRA or text)."""
    static_mode = config.static_branch if config.static_branch in ("lora", "text") else "lora"
    dynamic = PriorCondition(config.prompt, config.cfg_scale, "dynamic", cameras=cameras)
    static = PriorCondition(config.resolved_static_prompt, config.cfg_scale, "static", static_mode, cameras=cameras)
    return dynamic, static


def motion_direction(eps_dynamic: torch.Tensor, eps_static: torch.Tensor) -> torch.Tensor:
    """ε*_motion = ε_dynamic − ε_static (the paper's Eq. 4)."""
    return eps_dynamic - eps_static


def noised_pair(
    prior: VideoPrior,
    config: GuidanceConfig,
    latents_dynamic: torch.Tensor,
    latents_static: torch.Tensor,
    t: int,
    cond_dynamic: PriorCondition,
    cond_static: PriorCondition,
    generator: torch.Generator,
) -> tuple[torch.Tensor, torch.Tensor]:
    """x^d_t and x^s_t, by DDIM inversion (each with its own condition) or one shared random ε."""
    acp = prior.alphas_cumprod
    if config.noise == "inversion":
        inv_cfg = config.inversion_cfg_scale
        inv_d, inv_s = ddim_invert_many(
            prior,
            [
                (latents_dynamic, dataclasses.replace(cond_dynamic, cfg_scale=inv_cfg)),
                (latents_static, dataclasses.replace(cond_static, cfg_scale=inv_cfg)),
            ],
            t,
            config.inversion_steps_at(t),
        )
        return inv_d.latents, inv_s.latents
    noise = random_noise(latents_dynamic, generator)
    return add_noise(latents_dynamic.detach(), noise, acp, t), add_noise(latents_static.detach(), noise, acp, t)


def msd_guidance(
    prior: VideoPrior,
    config: GuidanceConfig,
    latents_dynamic: torch.Tensor,
    latents_static: torch.Tensor,
    t: int,
    cameras: object,
    generator: torch.Generator,
) -> GuidanceOutput:
    """The MSD loss on the dynamic latents.

    Args:
        prior: the video prior.
        config: guidance switches; ``static_branch`` must be ``"lora"`` or ``"text"``.
        latents_dynamic: ``[B, C, T, h, w]`` latents of the animated render (with grad).
        latents_static: ``[B, C, T, h, w]`` latents of the canonical render, same cameras.
        t: timestep.
        cameras: the cameras of both renders (passed to the prior in the condition).
        generator: for the random-noise ablation.

    Returns:
        :class:`GuidanceOutput`; ``loss.backward()`` puts ``w(t)(ε_dyn − ε_static)/B`` on the latents.
    """
    if config.static_branch not in ("lora", "text"):
        raise ValueError(
            f"MSD needs a static branch ('lora' or 'text'), got {config.static_branch!r}; "
            "static_branch 'none' is SDS (animus3d_train.guidance.sds)"
        )
    cond_d, cond_s = conditions(config, cameras)
    with torch.no_grad():
        x_d, x_s = noised_pair(prior, config, latents_dynamic, latents_static, t, cond_d, cond_s, generator)
        tt = timesteps_tensor(t, x_d.shape[0], x_d.device)
        eps_d, eps_s = prior.eps_many([(x_d, tt, cond_d), (x_s, tt, cond_s)])
        w = weight(config, prior.alphas_cumprod, t)
        grad = w * motion_direction(eps_d, eps_s)
    loss = surrogate_loss(latents_dynamic, grad)
    return GuidanceOutput(
        loss=loss,
        grad=grad,
        grad_norm=float(grad.norm()),
        t=int(t),
        weight=w,
        terms={"eps_dynamic_norm": float(eps_d.norm()), "eps_static_norm": float(eps_s.norm())},
    )
