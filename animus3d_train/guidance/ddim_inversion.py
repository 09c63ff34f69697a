"""Deterministic DDIM inversion to an arbitrary timestep (the paper's "faithful noise"), and DDIM
denoising back.

With ``ε = ε_θ(x_{t_k}, t_k, c)`` one inversion step is, as the paper writes it (§4.1.2)::

    x̂₀(x_{t_k}) = (x_{t_k} − √(1 − ᾱ_{t_k}) ε) / √ᾱ_{t_k}
    x_{t_{k+1}} = √ᾱ_{t_{k+1}} x̂₀ + √(1 − ᾱ_{t_{k+1}}) ε

walked over the grid ``0 = t_0 < t_1 < … < t_n = t`` (``n`` configurable, the grid evenly spaced
and rounded to integers). The clean latent is taken as ``x_{t_0}`` at ``t_0 = 0``, the first
timestep of the schedule, exactly as the paper starts its iteration. diffusers'
``DDIMInverseScheduler`` walks a fixed grid only, hence this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ..priors.base import PriorCondition, VideoPrior


@dataclass(frozen=True)
class InversionResult:
    """The end of a DDIM inversion.

    Attributes:
        latents: ``[B, C, T, h, w]`` x_t at the target timestep.
        eps: ``[B, C, T, h, w]`` the prediction ε_θ used in the last step.
        noise: ``[B, C, T, h, w]`` the noise the result implies,
            ``(x_t − √ᾱ_t x₀) / √(1 − ᾱ_t)`` (what SDS-with-inversion subtracts).
        timesteps: the grid walked, ``[t_0, …, t_n]``.
    """

    latents: torch.Tensor
    eps: torch.Tensor
    noise: torch.Tensor
    timesteps: tuple[int, ...]


def timestep_grid(t: int, steps: int) -> tuple[int, ...]:
    """``[0, …, t]``: ``steps`` evenly spaced integer intervals, duplicates removed.

    Raises:
        ValueError: ``t`` < 1 or ``steps`` < 1.
    """
    if int(t) < 1:
        raise ValueError(f"DDIM inversion: target timestep {t!r}: must be ≥ 1")
    if int(steps) < 1:
        raise ValueError(f"DDIM inversion: steps {steps!r}: must be ≥ 1")
    grid = torch.linspace(0, int(t), int(steps) + 1, dtype=torch.float64).round().long().tolist()
    return tuple(dict.fromkeys(int(g) for g in grid))


def _coef(alphas_cumprod: torch.Tensor, t: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    a = alphas_cumprod[int(t)]
    return a.sqrt().to(like), (1.0 - a).sqrt().to(like)


def predict_x0(x_t: torch.Tensor, eps: torch.Tensor, alphas_cumprod: torch.Tensor, t: int) -> torch.Tensor:
    """The paper's x̂₀ = (x_t − √(1 − ᾱ_t) ε) / √ᾱ_t."""
    sa, s1a = _coef(alphas_cumprod, t, x_t)
    return (x_t - s1a * eps) / sa


def _timesteps(t: int, batch: int, device: torch.device) -> torch.Tensor:
    return torch.full((batch,), int(t), dtype=torch.long, device=device)


@torch.no_grad()
def ddim_invert(prior: VideoPrior, latents: torch.Tensor, t: int, cond: PriorCondition, steps: int) -> InversionResult:
    """Invert clean latents to timestep ``t`` deterministically (no gradient flows through).

    Args:
        prior: the denoiser.
        latents: ``[B, C, T, h, w]`` clean latents x₀.
        t: target timestep, 1 ≤ t < 1000.
        cond: the condition of every ε_θ call (dynamic c or static c').
        steps: number of inversion steps n.

    Returns:
        :class:`InversionResult` with x_t, the last ε and the implied noise.
    """
    return ddim_invert_many(prior, [(latents, cond)], t, steps)[0]


@torch.no_grad()
def ddim_invert_many(
    prior: VideoPrior, items: Sequence[tuple[torch.Tensor, PriorCondition]], t: int, steps: int
) -> list[InversionResult]:
    """:func:`ddim_invert` of several latents (each with its own condition) walked together.

    Every grid step asks the prior for all the items' ε in one :meth:`VideoPrior.eps_many` call,
    so a prior that batches (ModelScope) inverts both MSD branches with one UNet call per step.
    Each result equals its own :func:`ddim_invert` up to floating-point rounding.

    Args:
        prior: the denoiser.
        items: ``(latents [B, C, T, h, w], condition)`` pairs.
        t: target timestep, 1 ≤ t < 1000.
        steps: number of inversion steps n.
    """
    acp = prior.alphas_cumprod
    if int(t) >= acp.shape[0]:
        raise ValueError(f"DDIM inversion: target timestep {t!r}: must be < {acp.shape[0]}")
    grid = timestep_grid(t, steps)
    x0s = [latents.detach() for latents, _ in items]
    xs = list(x0s)
    epss = [torch.zeros_like(x) for x in x0s]
    for t_k, t_next in zip(grid[:-1], grid[1:]):
        requests = [(x, _timesteps(t_k, x.shape[0], x.device), cond) for x, (_, cond) in zip(xs, items)]
        epss = prior.eps_many(requests)
        sa, s1a = _coef(acp, t_next, xs[0])
        xs = [sa * predict_x0(x, eps, acp, t_k) + s1a * eps for x, eps in zip(xs, epss)]
    sa, s1a = _coef(acp, grid[-1], xs[0])
    return [
        InversionResult(latents=x, eps=eps, noise=(x - sa * x0) / s1a, timesteps=grid)
        for x, eps, x0 in zip(xs, epss, x0s)
    ]


@torch.no_grad()
def ddim_denoise(prior: VideoPrior, latents: torch.Tensor, t: int, cond: PriorCondition, steps: int) -> torch.Tensor:
    """Deterministic DDIM sampling (η = 0) from timestep ``t`` back to ``t_0 = 0``.

    Walks the reverse of :func:`timestep_grid` with
    ``x_{t_{k−1}} = √ᾱ_{t_{k−1}} x̂₀(x_{t_k}) + √(1 − ᾱ_{t_{k−1}}) ε_θ(x_{t_k})``, so that
    ``ddim_denoise(ddim_invert(x₀))`` ≈ x₀ (the inverse walk, exact in the limit of many steps).

    Args:
        prior: the denoiser.
        latents: ``[B, C, T, h, w]`` x_t.
        t: its timestep.
        cond: the condition of every ε_θ call.
        steps: number of denoising steps.

    Returns:
        ``[B, C, T, h, w]`` the latents at ``t_0 = 0``.
    """
    acp = prior.alphas_cumprod
    grid = timestep_grid(t, steps)[::-1]
    x = latents.detach()
    for t_k, t_prev in zip(grid[:-1], grid[1:]):
        eps = prior.eps(x, _timesteps(t_k, x.shape[0], x.device), cond)
        x0_hat = predict_x0(x, eps, acp, t_k)
        sa, s1a = _coef(acp, t_prev, x)
        x = sa * x0_hat + s1a * eps
    return x
