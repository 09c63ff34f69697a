"""ModelScope text-to-video as the video prior of Motion Score Distillation (the paper's model).

The components (``UNet3DConditionModel``, the SD 2.1 ``AutoencoderKL``, ``CLIPTextModel`` and
``CLIPTokenizer``) come from the diffusers folder layout of ``ali-vilab/text-to-video-ms-1.7b``
(:mod:`~animus3d_train.priors.weights`); the noise schedule comes from its scheduler config.

- **ε_dynamic** is the base model; **ε_static** is the base model with the static LoRA
  (:mod:`~animus3d_train.priors.lora`) switched on, or the base model with the static prompt
  (``static_mode="text"``, the ablation).
- **CFG** ``ε_u + ω (ε_c − ε_u)`` with the empty prompt as the unconditional one, and with the
  same adapter state as the conditional half.
- **Batching.** :meth:`ModelScopePrior.eps_many` evaluates several requests (both MSD branches,
  both CFG halves) in one UNet call, the LoRA switched per sample.
- **Text embeddings** of every prompt are computed once and kept; the text encoder then goes to
  the CPU.
- **Encoding** is differentiable: ``[B, T, H, W, 3]`` in [0, 1] → ``[B, 4, T, H/8, W/8]``, the
  VAE posterior's mean times the VAE's scaling factor (the mean rather than a sample, so that the
  DDIM inversion of a render is deterministic).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from .base import PriorCondition, StaticVideoSampler, VideoPrior, apply_cfg
from .config import ModelScopePriorConfig, options_of
from .lora import StaticAdapter, load_adapter_file
from .weights import T2VComponents, config_digest, load_components

EpsRequest = tuple[torch.Tensor, torch.Tensor, PriorCondition]
"""One noise prediction to make: ``(latents [B, C, T, h, w], timesteps [B], condition)``."""


def resolve_dtype(name: str, device: torch.device) -> torch.dtype:
    """``"auto"`` → bf16 on CUDA where supported (else fp16), fp32 on CPU; or the named dtype."""
    if name == "auto":
        if device.type != "cuda":
            return torch.float32
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    table = {"bf16": torch.bfloat16, "fp16": torch.float16, "fp32": torch.float32}
    if device.type == "cpu" and name == "fp16":
        raise ValueError("modelscope prior: dtype fp16 is not supported on the CPU; use fp32 or bf16")
    return table[name]


def _checkpoint_blocks(unet: torch.nn.Module) -> int:
    """Wrap the UNet's down, mid and up blocks in ``torch.utils.checkpoint`` while grad is on.

    diffusers refuses ``enable_gradient_checkpointing()`` on ``UNet3DConditionModel``; this keeps
    each block's activations out of memory in stage 1's backward and recomputes them. Returns the
    number of blocks wrapped.
    """
    from torch.utils.checkpoint import checkpoint

    blocks = [*unet.down_blocks, *([unet.mid_block] if unet.mid_block is not None else []), *unet.up_blocks]
    for block in blocks:
        forward = block.forward

        def wrapped(*args: Any, _forward: Callable[..., Any] = forward, **kwargs: Any) -> Any:
            if torch.is_grad_enabled():
                return checkpoint(_forward, *args, use_reentrant=False, **kwargs)
            return _forward(*args, **kwargs)

        block.forward = wrapped
    return len(blocks)


def _placed(module: torch.nn.Module, device: torch.device, dtype: torch.dtype) -> torch.nn.Module:
    """``module`` frozen in eval mode on ``device`` in ``dtype`` (cast only when it differs)."""
    first = next(module.parameters())
    if first.dtype != dtype:
        module = module.to(dtype)
    if first.device != device:
        module = module.to(device)
    return module.eval().requires_grad_(False)


class ModelScopePrior(VideoPrior):
    """ModelScope T2V behind :class:`~animus3d_train.priors.base.VideoPrior`, with the static LoRA.

    Build it with :func:`build` (from a config) or from loaded components (tests, benchmarks).

    Args:
        components: the loaded model parts.
        config: the prior's typed config.
        device: where the UNet and VAE run.
        prompts: prompts whose embeddings are computed now (the empty prompt always is).
    """

    has_static_adapter = True
    adapter_lr = None  # stage 1 uses OptimConfig.adapter_lr (the paper's 1e-5)

    def __init__(
        self,
        components: T2VComponents,
        config: ModelScopePriorConfig,
        device: torch.device | str = "cpu",
        prompts: Sequence[str] = (),
    ) -> None:
        super().__init__()
        self.config = config
        self.device = torch.device(device)
        self.dtype = resolve_dtype(config.dtype, self.device)
        self.source = components.source
        self._alphas_cumprod = components.alphas_cumprod.to(torch.float64)
        self.unet = _placed(components.unet, self.device, self.dtype)
        self.vae = _placed(components.vae, self.device, self.dtype)
        self.text_encoder = components.text_encoder.eval().requires_grad_(False)
        self.tokenizer = components.tokenizer
        self.scaling_factor = float(getattr(self.vae.config, "scaling_factor", 0.18215))
        self.unet_digest = config_digest(self.unet.config)
        self.adapter = StaticAdapter(self.unet, config.lora_rank, config.lora_alpha, config.lora_targets)
        if config.unet_checkpoint:
            _checkpoint_blocks(self.unet)
        self._unet_call: Callable[..., Any] = self.unet
        if config.compile:
            self._unet_call = torch.compile(self.unet, dynamic=False)
        self.static_adapter_ready = False
        self.adapter_info: dict[str, Any] = {}
        self._embeddings: dict[str, torch.Tensor] = {}
        self.encode_prompts(["", *prompts])
        if config.adapter:
            self.load_adapter_file(config.adapter)

    # ------------------------------------------------------------------ text
    @torch.no_grad()
    def encode_prompts(self, prompts: Sequence[str]) -> None:
        """Compute and keep the text embeddings ``[1, 77, D]`` of ``prompts``, then move the text
        encoder to the CPU (it runs again only for a prompt never seen)."""
        todo = [p for p in dict.fromkeys(prompts) if p not in self._embeddings]
        if not todo:
            return
        encoder = self.text_encoder.to(self.device, self.dtype if self.device.type == "cuda" else torch.float32)
        tokens = self.tokenizer(
            list(todo),
            padding="max_length",
            max_length=self.tokenizer.model_max_length,
            truncation=True,
            return_tensors="pt",
        )
        hidden = encoder(tokens.input_ids.to(self.device))[0]
        for i, prompt in enumerate(todo):
            self._embeddings[prompt] = hidden[i : i + 1].to(self.dtype)
        self.text_encoder = encoder.to("cpu", torch.float32)
        if self.device.type == "cuda":
            torch.cuda.empty_cache()

    def embedding(self, prompt: str) -> torch.Tensor:
        """``[1, 77, D]`` embedding of ``prompt`` (computed on first use)."""
        if prompt not in self._embeddings:
            self.encode_prompts([prompt])
        return self._embeddings[prompt]

    # ------------------------------------------------------------------ VAE
    def encode(self, video: torch.Tensor) -> torch.Tensor:
        """Differentiable VAE encoding.

        Args:
            video: ``[B, T, H, W, 3]`` RGB in [0, 1]; H and W multiples of 8.

        Returns:
            ``[B, 4, T, H/8, W/8]`` float32 latents (posterior mean × scaling factor). A video
            whose frames are one frame expanded (stride 0 along T, as the trainer's static video
            is) is encoded once and the latent expanded: the VAE is per-frame, so that is exact.
        """
        if video.ndim != 5 or video.shape[-1] != 3:
            raise ValueError(f"modelscope prior: encode: video shape {tuple(video.shape)}: expected [B, T, H, W, 3]")
        b, t, h, w, _ = video.shape
        if t > 1 and video.stride(1) == 0:  # one frame expanded over T (the static video): encode it once
            return self.encode(video[:, :1]).expand(-1, -1, t, -1, -1)
        if h % 8 or w % 8:
            raise ValueError(
                f"modelscope prior: encode: frame size {h}×{w}: must be a multiple of 8 (the VAE's factor)"
            )
        frames = (video.permute(0, 1, 4, 2, 3).reshape(b * t, 3, h, w) * 2.0 - 1.0).to(self.dtype)
        chunk = self.config.vae_chunk or frames.shape[0]
        parts = []
        for start in range(0, frames.shape[0], chunk):
            piece = frames[start : start + chunk]
            if self.config.vae_checkpoint and torch.is_grad_enabled() and piece.requires_grad:
                from torch.utils.checkpoint import checkpoint

                parts.append(checkpoint(self._encode_frames, piece, use_reentrant=False))
            else:
                parts.append(self._encode_frames(piece))
        latents = torch.cat(parts, dim=0).float()
        c, lh, lw = latents.shape[1:]
        return latents.reshape(b, t, c, lh, lw).permute(0, 2, 1, 3, 4)

    def _encode_frames(self, frames: torch.Tensor) -> torch.Tensor:
        return self.vae.encode(frames).latent_dist.mean * self.scaling_factor

    @torch.no_grad()
    def decode(self, latents: torch.Tensor) -> torch.Tensor:
        """``[B, 4, T, h, w]`` latents → ``[B, T, 8h, 8w, 3]`` RGB in [0, 1] (for previews, no grad)."""
        b, c, t, h, w = latents.shape
        flat = latents.permute(0, 2, 1, 3, 4).reshape(b * t, c, h, w).to(self.dtype) / self.scaling_factor
        images = torch.cat([self.vae.decode(x).sample for x in flat.split(self.config.vae_chunk or b * t)], dim=0)
        images = ((images.float() + 1.0) * 0.5).clamp(0.0, 1.0)
        return images.reshape(b, t, 3, 8 * h, 8 * w).permute(0, 1, 3, 4, 2)

    # ------------------------------------------------------------------ UNet
    @staticmethod
    def _uses_adapter(cond: PriorCondition) -> bool:
        return cond.distribution == "static" and cond.static_mode == "lora"

    def _unet(
        self, latents: torch.Tensor, t: torch.Tensor, text: torch.Tensor, adapter: Sequence[bool]
    ) -> torch.Tensor:
        self.adapter.set(list(adapter))
        out = self._unet_call(latents.to(self.dtype), t, encoder_hidden_states=text, return_dict=False)[0]
        return out

    def eps(self, latents: torch.Tensor, t: torch.Tensor, cond: PriorCondition) -> torch.Tensor:
        """ε prediction ``[B, C, T, h, w]`` (float32) for one condition, CFG applied."""
        return self.eps_many([(latents, t, cond)])[0]

    @torch.no_grad()
    def eps_many(self, requests: Sequence[EpsRequest]) -> list[torch.Tensor]:
        """ε predictions for several requests, in one UNet call when ``batch_branches`` is on.

        Each request is ``(latents [B, C, T, h, w], t [B], condition)``; a request with CFG
        (ω ≠ 1) adds an unconditional half with the empty prompt and the same adapter state.

        Returns:
            One ``[B, C, T, h, w]`` float32 tensor per request, CFG applied.
        """
        rows: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor, bool]] = []
        for latents, t, cond in requests:
            on = self._uses_adapter(cond)
            b = latents.shape[0]
            if cond.cfg_scale != 1.0:
                rows.append((latents, t, self.embedding("").expand(b, -1, -1), on))
            rows.append((latents, t, self.embedding(cond.prompt).expand(b, -1, -1), on))
        if self.config.batch_branches and len(rows) > 1:
            flags = [on for x, _, _, on in rows for _ in range(x.shape[0])]
            out = self._unet(
                torch.cat([r[0] for r in rows]), torch.cat([r[1] for r in rows]), torch.cat([r[2] for r in rows]), flags
            )
            preds = list(out.float().split([r[0].shape[0] for r in rows]))
        else:
            preds = [self._unet(x, t, e, [on] * x.shape[0]).float() for x, t, e, on in rows]
        results = []
        for _, _, cond in requests:
            if cond.cfg_scale != 1.0:
                eps_u, eps_c = preds.pop(0), preds.pop(0)
                results.append(apply_cfg(eps_c, eps_u, cond.cfg_scale))
            else:
                results.append(preds.pop(0))
        return results

    # ------------------------------------------------------------------ stage 1
    def adapter_loss(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor, prompt: str) -> torch.Tensor:
        """The paper's ``L_diff = ‖ε_lora(x^s_t, t, c') − ε‖²`` (mean), adapter on, with grad to the LoRA.

        Args:
            x0: ``[B, 4, T, h, w]`` clean latents of static renders.
            t: ``[B]`` timesteps.
            noise: ``[B, 4, T, h, w]`` the ε added.
            prompt: c' (or ``""`` for the unconditional share).
        """
        a = self.alphas_cumprod.to(x0.device)[t].to(x0.dtype).reshape(-1, 1, 1, 1, 1)
        x_t = a.sqrt() * x0 + (1.0 - a).sqrt() * noise
        text = self.embedding(prompt).expand(x0.shape[0], -1, -1)
        pred = self._unet(x_t, t, text, [True] * x0.shape[0]).float()
        return ((pred - noise) ** 2).mean()

    def fit_static_adapter(
        self,
        sample_static: StaticVideoSampler,
        cond: PriorCondition,
        steps: int,
        lr: float,
        generator: torch.Generator,
        log: Callable[[int, dict[str, float]], None] | None = None,
    ) -> list[float]:
        """Stage 1: train only the LoRA on static renders with ``L_diff`` (AdamW, ``lr``).

        Each step draws ``adapter_batch`` static videos from random cameras, a timestep in
        ``adapter_t_range`` and ε from ``generator``; with probability ``adapter_uncond_prob`` the
        step uses the empty prompt instead of c'. The base weights stay frozen.
        """
        params = self.adapter.parameters()
        opt = torch.optim.AdamW(params, lr=lr, weight_decay=0.0)
        n = self.num_timesteps
        lo, hi = (max(0, min(n - 1, round(f * n))) for f in self.config.adapter_t_range)
        self.encode_prompts([cond.prompt])
        losses: list[float] = []
        self.adapter.set(True)
        for p in params:
            p.requires_grad_(True)
        try:
            for step in range(int(steps)):
                videos = [sample_static(generator)[0] for _ in range(self.config.adapter_batch)]
                with torch.no_grad():  # one encode per video keeps a static video's one-frame shortcut
                    x0 = torch.cat([self.encode(v) for v in videos], dim=0)
                g = generator.device
                t = torch.randint(lo, hi + 1, (x0.shape[0],), generator=generator, device=g).to(x0.device)
                noise = torch.randn(x0.shape, generator=generator, device=g, dtype=x0.dtype).to(x0.device)
                uncond = float(torch.rand((), generator=generator, device=g)) < self.config.adapter_uncond_prob
                loss = self.adapter_loss(x0, t, noise, "" if uncond else cond.prompt)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                value = float(loss.detach())
                losses.append(value)
                if log is not None:
                    log(step, {"loss_diff": value, "t": int(t[0]), "uncond": int(uncond)})
        finally:
            for p in params:
                p.requires_grad_(False)
                p.grad = None
        self.static_adapter_ready = True
        self.adapter_info = {"static_prompt": cond.prompt, "steps": int(steps), "lr": float(lr)}
        return losses

    # ------------------------------------------------------------------ adapter state
    def adapter_state(self) -> dict[str, torch.Tensor]:
        """The LoRA tensors (float32, CPU)."""
        return self.adapter.state()

    def load_adapter_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore the LoRA tensors of a checkpoint."""
        self.adapter.load_state(state, where="checkpoint")
        self.static_adapter_ready = True

    def adapter_metadata(self) -> dict[str, Any]:
        """What an adapter file must agree on to be reused: LoRA shape and the UNet's config digest."""
        return {
            **self.adapter.metadata(),
            "unet_config_digest": self.unet_digest,
            "weights": self.source,
            **self.adapter_info,
        }

    def load_adapter_file(self, path: str) -> None:
        """Load a static adapter saved by an earlier run (``--adapter``); stage 1 is then skipped.

        Raises:
            ValueError: the adapter was trained for another UNet or another LoRA shape.
        """
        tensors, meta = load_adapter_file(path)
        mine = self.adapter.metadata()
        for key in ("rank", "alpha", "targets"):
            if meta.get(key) != mine[key]:
                raise ValueError(f"static adapter {path}: {key} {meta.get(key)!r}, but this prior uses {mine[key]!r}")
        if meta.get("unet_config_digest") != self.unet_digest:
            raise ValueError(
                f"static adapter {path}: trained for a UNet with config digest {meta.get('unet_config_digest')!r}, "
                f"this one is {self.unet_digest!r} ({self.source})"
            )
        self.adapter.load_state(tensors, where=f"static adapter {path}")
        self.static_adapter_ready = True
        self.adapter_info = {k: meta[k] for k in ("static_prompt", "steps", "lr") if k in meta}

    def describe(self) -> str:
        """One line: the model, its dtype and the adapter."""
        state = "fitted" if self.static_adapter_ready else "not fitted yet"
        return (
            f"ModelScope text-to-video ({self.source}, {str(self.dtype).replace('torch.', '')}, "
            f"static LoRA r={self.adapter.rank} α={self.adapter.alpha:g} on {'/'.join(self.adapter.targets)}: "
            f"{self.adapter.count():,} parameters, {state})"
        )

    def __repr__(self) -> str:
        return f"ModelScopePrior({self.describe()})"

    def options(self) -> dict[str, Any]:
        """The prior's config as JSON options."""
        return options_of(self.config)


def build(config: ModelScopePriorConfig, device: torch.device | str, prompts: Sequence[str]) -> ModelScopePrior:
    """Load the weights the config names and build the prior on ``device``.

    Raises:
        PriorWeightsError: the weights are missing or incomplete (the message says where it looked).
    """
    dev = torch.device(device)
    components = load_components(config.weights, config.variant, resolve_dtype(config.dtype, dev))
    return ModelScopePrior(components, config, dev, prompts)
