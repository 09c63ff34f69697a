"""What every score-distillation loss shares: the output record, w(t), the timestep schedule and
the stop-gradient surrogate."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..config import GuidanceConfig


@dataclass(frozen=True)
class GuidanceOutput:
    """One guidance evaluation.

    Attributes:
        loss: scalar surrogate loss; its gradient w.r.t. the latents is ``grad / B``.
        grad: ``[B, C, T, h, w]`` the (detached) score-distillation gradient on the latents.
        grad_norm: ‖grad‖₂ over all elements.
        t: the timestep used.
        weight: w(t).
        terms: named scalars for the log (norms of the two ε predictions …).
    """

    loss: torch.Tensor
    grad: torch.Tensor
    grad_norm: float
    t: int
    weight: float
    terms: dict[str, float] = field(default_factory=dict)


def weight(config: GuidanceConfig, alphas_cumprod: torch.Tensor, t: int) -> float:
    """w(t): ``1 − ᾱ_t`` (``"sds"``) or ``√((1 − ᾱ_t)/ᾱ_t)`` (``"ism"``)."""
    a = float(alphas_cumprod[int(t)])
    if config.weighting == "sds":
        return 1.0 - a
    return ((1.0 - a) / a) ** 0.5


def timestep_at(
    config: GuidanceConfig, step: int, total: int, generator: torch.Generator, num_timesteps: int = 1000
) -> int:
    """The timestep of stage-2 step ``step`` of ``total``.

    ``"linear"`` anneals ``t_max → t_min`` (fractions of ``num_timesteps``) over the stage;
    ``"random"`` draws uniformly in ``[t_min, t_max]`` from ``generator``. The result is an
    integer in ``[1, num_timesteps − 1]``.
    """
    if config.t_schedule == "linear":
        u = step / max(total - 1, 1)
        frac = config.t_max + (config.t_min - config.t_max) * min(max(u, 0.0), 1.0)
    else:
        r = float(torch.rand((), generator=generator, dtype=torch.float64))
        frac = config.t_min + (config.t_max - config.t_min) * r
    return int(min(max(round(frac * num_timesteps), 1), num_timesteps - 1))


def surrogate_loss(latents: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """The stop-gradient surrogate whose gradient is ``grad / B``.

    We want the optimiser to see ``∂L/∂z = g`` for a ``g`` that is not the gradient of any loss
    we can write down (the score difference). Take ``L(z) = ½ ‖z − sg(z − g)‖² / B``, where
    ``sg`` stops the gradient: the target ``y = sg(z − g)`` is a constant, so
    ``∂L/∂z = (z − y) / B = (z − (z − g)) / B = g / B``, and the chain rule carries ``g``
    through the encoder and the renderer into the motion field: ``∂L/∂φ = (g / B) ∂z/∂φ``,
    the paper's ``w(t)(ε_dynamic − ε_static) ∂x/∂φ`` (the U-Net Jacobian omitted, as in SDS).
    The value of ``L`` is ``½‖g‖²/B``: a monitor, not something to minimise directly.
    """
    target = (latents - grad).detach()
    return 0.5 * ((latents - target) ** 2).sum() / latents.shape[0]


def add_noise(latents: torch.Tensor, noise: torch.Tensor, alphas_cumprod: torch.Tensor, t: int) -> torch.Tensor:
    """``x_t = √ᾱ_t x₀ + √(1 − ᾱ_t) ε`` (the paper's Eq. 1)."""
    a = alphas_cumprod[int(t)]
    return a.sqrt().to(latents) * latents + (1.0 - a).sqrt().to(latents) * noise


def random_noise(like: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Standard normal noise shaped like ``like``, drawn from ``generator`` (on its device), moved to ``like``'s."""
    return torch.randn(like.shape, generator=generator, dtype=like.dtype, device=generator.device).to(like.device)


def timesteps_tensor(t: int, batch: int, device: torch.device) -> torch.Tensor:
    """``[B]`` long tensor filled with ``t``."""
    return torch.full((batch,), int(t), dtype=torch.long, device=device)
