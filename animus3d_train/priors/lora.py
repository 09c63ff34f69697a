"""The static adapter: LoRA on the UNet's attention projections, switched per call or per sample.

``UNet3DConditionModel`` has no PEFT mixin (no ``add_adapter``), so the adapter is attached with
``peft.inject_adapter_in_model`` and toggled on every injected layer. Besides "all on" and "all
off", :class:`StaticAdapter` can switch it **per sample** within one batch: a forward hook on each
LoRA ``B`` matrix multiplies the LoRA term by a 0/1 mask, so one UNet call evaluates the dynamic
branch (adapter off) and the static branch (adapter on) together. The mask is repeated over the
rows that the UNet folds into the batch (frames in spatial attention, pixels in temporal
attention); diffusers folds both batch-major, so sample ``b`` owns rows ``b·k … b·k + k − 1``.

With the adapter off for every sample the injected layers are disabled outright, so the output is
bit-identical to the base model's.

Adapters are saved as safetensors with JSON metadata (never pickle) by :func:`save_adapter_file`.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from animus3d_io.atomic import write_atomically

ADAPTER_NAME = "static"
ADAPTER_FORMAT = "animus3d.static_adapter"
ADAPTER_VERSION = 1


class StaticAdapter:
    """A LoRA adapter injected into ``model`` (in place), with per-call and per-sample switching.

    Args:
        model: the UNet (any ``torch.nn.Module`` with matching ``Linear`` layers).
        rank: LoRA rank r.
        alpha: LoRA α (scale α/r).
        targets: module-name suffixes that get LoRA (``to_q``, ``to_k``, ``to_v``, ``to_out.0``).

    The LoRA weights are float32 whatever the base model's dtype (they are what stage 1 trains);
    every other parameter of ``model`` is frozen.
    """

    def __init__(self, model: torch.nn.Module, rank: int, alpha: float, targets: Sequence[str]) -> None:
        from peft import LoraConfig, inject_adapter_in_model
        from peft.tuners.tuners_utils import BaseTunerLayer

        self.rank = int(rank)
        self.alpha = float(alpha)
        self.targets = tuple(targets)
        config = LoraConfig(
            r=self.rank, lora_alpha=self.alpha, target_modules=list(self.targets), lora_dropout=0.0, bias="none"
        )
        inject_adapter_in_model(config, model, adapter_name=ADAPTER_NAME)
        self.model = model
        self.layers = [m for m in model.modules() if isinstance(m, BaseTunerLayer)]
        if not self.layers:
            raise ValueError(f"static adapter: no module of the model matches the LoRA targets {list(self.targets)}")
        for p in model.parameters():
            p.requires_grad_(False)
        self.names = [n for n, _ in model.named_parameters() if _is_adapter_param(n)]
        with torch.no_grad():
            for _, p in self._named():
                p.data = p.data.float()
        self._mask: torch.Tensor | None = None
        self._hooks = [layer.lora_B[ADAPTER_NAME].register_forward_hook(self._apply_mask) for layer in self.layers]
        self._enabled: bool | None = None
        self.set(False)

    # ------------------------------------------------------------------ switching
    def _apply_mask(self, module: torch.nn.Module, inputs: Any, output: torch.Tensor) -> torch.Tensor | None:
        mask = self._mask
        if mask is None:
            return None
        rows = output.shape[0]
        if rows % mask.shape[0]:
            raise RuntimeError(
                f"static adapter: a LoRA layer saw {rows} rows, not a multiple of the {mask.shape[0]} samples"
            )
        per_row = mask.repeat_interleave(rows // mask.shape[0]).to(output.dtype)
        return output * per_row.view(-1, *([1] * (output.ndim - 1)))

    def _enable(self, enabled: bool) -> None:
        if self._enabled is enabled:
            return
        for layer in self.layers:
            layer.enable_adapters(enabled)
        self._enabled = enabled
        # enable_adapters(True) marks the adapter trainable again; keep requires_grad for stage 1 only
        for _, p in self._named():
            p.requires_grad_(False)

    def set(self, on: bool | Sequence[bool]) -> None:
        """Switch the adapter: ``True``/``False`` for the whole batch, or one flag per sample."""
        if isinstance(on, bool):
            flags = [on]
        else:
            flags = [bool(f) for f in on]
        if all(flags):
            self._mask = None
            self._enable(True)
        elif not any(flags):
            self._mask = None
            self._enable(False)
        else:
            device = next(iter(self.parameters())).device
            self._mask = torch.tensor(flags, dtype=torch.float32, device=device)
            self._enable(True)

    # ------------------------------------------------------------------ parameters and state
    def _named(self) -> list[tuple[str, torch.nn.Parameter]]:
        params = dict(self.model.named_parameters())
        return [(n, params[n]) for n in self.names]

    def parameters(self) -> list[torch.nn.Parameter]:
        """The LoRA parameters (float32), in a fixed order."""
        return [p for _, p in self._named()]

    def count(self) -> int:
        """Number of LoRA parameters."""
        return sum(p.numel() for p in self.parameters())

    def state(self) -> dict[str, torch.Tensor]:
        """``{parameter name: tensor}`` copies (CPU), for checkpoints and adapter files."""
        return {n: p.detach().to("cpu", copy=True) for n, p in self._named()}

    def load_state(self, state: dict[str, torch.Tensor], where: str = "adapter") -> None:
        """Copy ``state`` (from :meth:`state`) into the LoRA parameters.

        Raises:
            ValueError: missing or unexpected names, or a shape that differs (named).
        """
        have = set(self.names)
        missing = sorted(have - set(state))
        unexpected = sorted(set(state) - have)
        if missing or unexpected:
            raise ValueError(
                f"{where}: LoRA tensors do not match this model: {len(missing)} missing (first {missing[:2]}), "
                f"{len(unexpected)} unexpected (first {unexpected[:2]})"
            )
        with torch.no_grad():
            for n, p in self._named():
                value = state[n]
                if tuple(value.shape) != tuple(p.shape):
                    raise ValueError(f"{where}: {n}: shape {tuple(value.shape)}, expected {tuple(p.shape)}")
                if not torch.isfinite(value).all():
                    raise ValueError(f"{where}: {n}: holds non-finite values")
                p.copy_(value.to(p.device, p.dtype))

    def metadata(self) -> dict[str, Any]:
        """What an adapter file records about the adapter itself."""
        return {"rank": self.rank, "alpha": self.alpha, "targets": list(self.targets), "parameters": self.count()}


def _is_adapter_param(name: str) -> bool:
    return (".lora_A." in name or ".lora_B." in name) and f".{ADAPTER_NAME}." in name


def save_adapter_file(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> Path:
    """Write an adapter as safetensors, ``metadata`` as JSON in the header (atomic).

    Args:
        path: the ``.safetensors`` file.
        tensors: name → tensor (from :meth:`StaticAdapter.state`).
        metadata: JSON-serialisable facts (rank, α, targets, base model digest, prompt, steps).
    """
    from safetensors.torch import save_file

    meta = {"format": ADAPTER_FORMAT, "version": str(ADAPTER_VERSION), "animus3d": json.dumps(metadata, sort_keys=True)}
    cpu = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    path = Path(path)
    write_atomically(path, lambda tmp: save_file(cpu, str(tmp), metadata=meta))
    return path


def load_adapter_file(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Read what :func:`save_adapter_file` wrote.

    Raises:
        ValueError: not an animus3d adapter file (named), or an unreadable header.
        FileNotFoundError: no such file.
    """
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"static adapter {path}: no such file (an earlier run writes <run>/static_adapter.safetensors)"
        )
    try:
        with safe_open(str(path), framework="pt") as f:
            header = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error types; report them located
        raise ValueError(f"static adapter {path}: not a readable safetensors file ({exc})") from None
    if header.get("format") != ADAPTER_FORMAT:
        raise ValueError(f"static adapter {path}: format {header.get('format')!r}, expected {ADAPTER_FORMAT!r}")
    if header.get("version") != str(ADAPTER_VERSION):
        raise ValueError(
            f"static adapter {path}: version {header.get('version')!r}; this build reads {ADAPTER_VERSION}"
        )
    try:
        meta = json.loads(header.get("animus3d", "{}"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"static adapter {path}: metadata is not JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ValueError(f"static adapter {path}: metadata is {type(meta).__name__}, expected an object")
    return tensors, meta
