"""Building the prior a run config names (``reference`` or ``modelscope``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch

from .base import VideoPrior
from .config import ModelScopePriorConfig, ReferencePriorConfig, prior_config


def build_prior(
    config: Any,
    render_video: Callable[[Any, Any], torch.Tensor],
    canonical: Any,
    times: torch.Tensor,
    up: tuple[float, float, float],
) -> VideoPrior:
    """The prior ``config.prior`` names, with its typed options from ``config.prior_options``.

    Args:
        config: the :class:`~animus3d_train.config.RunConfig`.
        render_video: the trainer's renderer (the reference prior renders its ground truth with it).
        canonical: the T=1 canonical :class:`~animus3d_train.render.SplatTensors` (unit box).
        times: ``[T]`` frame times in seconds.
        up: the unit up vector of the training frame.

    Raises:
        ValueError: unknown prior, unknown option or bad value (the message lists the valid ones).
        PriorWeightsError: the ModelScope weights are missing or incomplete.
    """
    options = prior_config(config.prior, config.prior_options)
    if isinstance(options, ReferencePriorConfig):
        return _reference(options, render_video, canonical, times, up)
    if isinstance(options, ModelScopePriorConfig):
        from .modelscope import build

        gc = config.guidance
        prompts = [gc.prompt, gc.resolved_static_prompt]
        return build(options, config.train.device, prompts)
    raise ValueError(f"prior {config.prior!r}: no builder")  # pragma: no cover - PRIOR_CONFIGS and this agree


def _reference(
    options: ReferencePriorConfig,
    render_video: Callable[[Any, Any], torch.Tensor],
    canonical: Any,
    times: torch.Tensor,
    up: tuple[float, float, float],
) -> VideoPrior:
    from .motions import motion_by_name, motion_offsets
    from .reference import ReferencePrior

    base = motion_by_name(options.motion)
    amplitude = options.amplitude
    motion = base if amplitude is None else (lambda m, u, v: base(m, u, v, amplitude=float(amplitude)))
    t0, t1 = float(times[0]), float(times[-1])
    phases = (times.to(torch.float64) - t0) / max(t1 - t0, 1e-12)
    up_tensor = torch.tensor(up, dtype=torch.float32, device=canonical.device)
    offsets = motion_offsets(motion, canonical.means[0], phases, up_tensor)
    return ReferencePrior(
        render_video,
        canonical,
        offsets,
        sigma=options.sigma,
        text_leak=options.text_leak,
        appearance_bias=options.appearance_bias,
    )
