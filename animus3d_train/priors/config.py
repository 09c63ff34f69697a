"""Typed configs of the video priors, parsed from ``RunConfig.prior_options``.

``RunConfig`` keeps ``prior_options`` as a plain JSON object so that ``config.json`` stays one
readable file; every prior turns it into its own frozen dataclass here, once, with one parser that
refuses an unknown or badly typed option with a message naming the valid ones.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any, TypeVar

from animus3d_io.options import OptionValueError, parse_value

MODELSCOPE_HUB_ID = "ali-vilab/text-to-video-ms-1.7b"
"""The diffusers layout of ModelScope text-to-video on the Hugging Face hub (the paper's model)."""

DTYPES = ("auto", "bf16", "fp16", "fp32")
LORA_TARGETS = ("to_q", "to_k", "to_v", "to_out.0")

C = TypeVar("C")


def _coerce(prior: str, name: str, value: Any, annotation: Any) -> Any:
    """``value`` as the field's declared type (the one parser of :mod:`animus3d_io.options`), or a
    ValueError naming the prior and the option."""
    try:
        return parse_value(annotation, value)
    except OptionValueError as exc:
        raise ValueError(f"{prior} prior option {name}={value!r}: {exc}") from None


def parse_options(cls: type[C], prior: str, options: dict[str, Any]) -> C:
    """Build the frozen dataclass ``cls`` from a JSON/CLI options dict.

    Strings are accepted for every field (``"false"``, ``"0.5"``, ``"a,b"``), so CLI values and
    JSON values go through the same parser.

    Raises:
        ValueError: an unknown option (the message lists the valid ones) or a badly typed value.
    """
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ValueError(f"{prior} prior: unknown options {unknown}; valid options: {', '.join(names)}")
    values = {k: _coerce(prior, k, v, hints[k]) for k, v in options.items()}
    return cls(**values)


def options_of(config: Any) -> dict[str, Any]:
    """The JSON options dict of a prior config (inverse of :func:`parse_options`)."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


@dataclass(frozen=True)
class ReferencePriorConfig:
    """The reference prior: an exact Gaussian denoiser for testing, NOT a video model.

    Attributes:
        motion: the known ground-truth motion (``sway``, ``translate``, ``hop``).
        amplitude: scales the motion (None = the motion's own default).
        sigma: s, the standard deviation of both distributions (latent units).
        text_leak: λ_text, the share of motion in the static-text distribution.
        appearance_bias: a constant added to both means (a model whose colours are off).
    """

    motion: str = "sway"
    amplitude: float | None = None
    sigma: float = 0.1
    text_leak: float = 0.5
    appearance_bias: float = 0.0


@dataclass(frozen=True)
class ModelScopePriorConfig:
    """ModelScope text-to-video (UNet3D + SD 2.1 VAE + OpenCLIP-H text tower) as the video prior.

    Attributes:
        weights: a local folder in the diffusers layout of ``ali-vilab/text-to-video-ms-1.7b``
            (``model_index.json``, ``unet/``, ``vae/``, ``text_encoder/``, ``tokenizer/``,
            ``scheduler/``), or a hub id passed to diffusers as is (needs network or a hub cache).
        variant: weights variant file name part (``"fp16"`` loads ``*.fp16.safetensors``); empty
            for the plain files.
        dtype: ``"auto"`` (bf16 on CUDA where supported, else fp16; fp32 on CPU), ``"bf16"``,
            ``"fp16"`` or ``"fp32"``. The LoRA weights and their optimiser stay fp32.
        lora_rank: LoRA rank r (paper: 4).
        lora_alpha: LoRA α (paper: 4), so the LoRA scale α/r is 1.
        lora_targets: attention projections that get LoRA, in spatial AND temporal attention.
        adapter: a static adapter saved by an earlier run (``static_adapter.safetensors``); when
            set, stage 1 is skipped and this adapter is used.
        adapter_batch: static videos per stage-1 step.
        adapter_t_range: stage-1 timesteps drawn uniformly from this range (fractions of 1000).
        adapter_uncond_prob: share of stage-1 steps trained with the empty prompt, so that the
            static model's unconditional prediction (used by CFG on the static branch) also
            models the static object. Ours; the paper does not say.
        vae_chunk: frames per VAE encoder call (0 = all frames at once); smaller saves memory.
        vae_checkpoint: recompute the VAE encoder's activations in the backward pass (stage 2's
            render → latent gradient) instead of keeping them: less memory, more time.
        unet_checkpoint: checkpoint the UNet's blocks in stage 1's backward (diffusers refuses
            gradient checkpointing on ``UNet3DConditionModel``, so we wrap the blocks ourselves).
        batch_branches: evaluate both MSD branches and both CFG halves in one batched UNet call
            (the LoRA switched per sample), instead of one call per branch and half.
        compile: ``torch.compile`` the UNet (CUDA only; the first calls compile).
    """

    weights: str = MODELSCOPE_HUB_ID
    variant: str = ""
    dtype: str = "auto"
    lora_rank: int = 4
    lora_alpha: float = 4.0
    lora_targets: tuple[str, ...] = LORA_TARGETS
    adapter: str = ""
    adapter_batch: int = 1
    adapter_t_range: tuple[float, float] = (0.02, 0.98)
    adapter_uncond_prob: float = 0.1
    vae_chunk: int = 0
    vae_checkpoint: bool = False
    unet_checkpoint: bool = False
    batch_branches: bool = True
    compile: bool = False

    def __post_init__(self) -> None:
        part = "modelscope prior"
        if not self.weights:
            raise ValueError(f"{part}: weights is empty: pass a folder or a hub id ({MODELSCOPE_HUB_ID})")
        if self.dtype not in DTYPES:
            raise ValueError(f"{part}: dtype {self.dtype!r}: must be one of {DTYPES}")
        if self.lora_rank < 1:
            raise ValueError(f"{part}: lora_rank {self.lora_rank!r}: must be ≥ 1")
        if not self.lora_alpha > 0:
            raise ValueError(f"{part}: lora_alpha {self.lora_alpha!r}: must be > 0")
        if not self.lora_targets:
            raise ValueError(f"{part}: lora_targets is empty")
        if self.adapter_batch < 1:
            raise ValueError(f"{part}: adapter_batch {self.adapter_batch!r}: must be ≥ 1")
        lo, hi = self.adapter_t_range
        if not 0.0 <= lo < hi <= 1.0:
            raise ValueError(f"{part}: adapter_t_range {self.adapter_t_range!r}: need 0 ≤ low < high ≤ 1")
        if not 0.0 <= self.adapter_uncond_prob < 1.0:
            raise ValueError(f"{part}: adapter_uncond_prob {self.adapter_uncond_prob!r}: must be in [0, 1)")
        if self.vae_chunk < 0:
            raise ValueError(f"{part}: vae_chunk {self.vae_chunk!r}: must be ≥ 0")


PRIOR_CONFIGS: dict[str, type] = {"reference": ReferencePriorConfig, "modelscope": ModelScopePriorConfig}
"""Prior name → its typed config."""


def prior_config(name: str, options: dict[str, Any]) -> Any:
    """The typed config of prior ``name`` from ``RunConfig.prior_options``.

    Raises:
        ValueError: unknown prior, unknown option or bad value.
    """
    if name not in PRIOR_CONFIGS:
        raise ValueError(f"prior {name!r}: must be one of {sorted(PRIOR_CONFIGS)}")
    return parse_options(PRIOR_CONFIGS[name], name, dict(options))
