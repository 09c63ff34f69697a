"""Finding and loading the refinement model's components from the diffusers folder layout.

Wan 2.1 T2V 1.3B (``Wan-AI/Wan2.1-T2V-1.3B-Diffusers``) and LTX-Video (``Lightricks/LTX-Video``)
share one layout::

    <root>/model_index.json
    <root>/transformer/   config.json + diffusion_pytorch_model[.<variant>].safetensors (or an index)
    <root>/vae/           config.json + diffusion_pytorch_model[.<variant>].safetensors
    <root>/text_encoder/  config.json + model[.<variant>].safetensors (or an index)
    <root>/tokenizer/     tokenizer.json or spiece.model
    <root>/scheduler/     scheduler_config.json

As for the ModelScope prior (:mod:`animus3d_train.priors.weights`), a local folder is checked part
by part before anything loads and then loaded with ``local_files_only=True``; any other string is
a hub id passed to diffusers as is; only safetensors are loaded (``.bin`` files are pickles).

Each part loads on its own (:class:`PretrainedSource`), so the 5.7 B-parameter text encoder can be
loaded, used once and freed before the transformer is loaded at all.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from ..priors.weights import PriorWeightsError, weights_problem

_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.\-]*/[\w.\-]+$")


class RefineWeightsError(PriorWeightsError):
    """The refinement model's weights could not be found or are incomplete; the message says where
    we looked and how to get them."""


@dataclass(frozen=True)
class ModelSpec:
    """Which classes make up one rectified-flow text-to-video model in diffusers.

    Attributes:
        name: ``"wan"`` or ``"ltx"``.
        title: the model's name for messages.
        hub_id: its diffusers repository on the Hugging Face hub.
        transformer: the diffusers class of ``transformer/``.
        vae: the diffusers class of ``vae/``.
        text_encoder: the transformers class of ``text_encoder/``.
        licence: the weights' licence as the model card states it (we ship none).
    """

    name: str
    title: str
    hub_id: str
    transformer: str
    vae: str
    text_encoder: str
    licence: str

    @property
    def folder(self) -> str:
        """The local folder name the download hint suggests."""
        return "./" + self.hub_id.split("/")[-1]

    def download_hint(self, flag: str = "--refine-weights") -> str:
        """How to get the weights, as the last lines of every error message."""
        return (
            "Download the model once where there is network, e.g.\n"
            f"    hf download {self.hub_id} --local-dir {self.folder}\n"
            f"(its licence is the model card's: {self.licence}), then pass the folder: {flag} {self.folder}"
        )


SPECS: dict[str, ModelSpec] = {
    "wan": ModelSpec(
        "wan",
        "Wan 2.1 T2V 1.3B",
        "Wan-AI/Wan2.1-T2V-1.3B-Diffusers",
        "WanTransformer3DModel",
        "AutoencoderKLWan",
        "UMT5EncoderModel",
        "Apache-2.0",
    ),
    "ltx": ModelSpec(
        "ltx",
        "LTX-Video",
        "Lightricks/LTX-Video",
        "LTXVideoTransformer3DModel",
        "AutoencoderKLLTXVideo",
        "T5EncoderModel",
        "the LTX-Video licence",
    ),
}
"""The supported refinement models, by :attr:`~animus3d_train.refine.config.RefineConfig.model`."""


def check_weights_folder(root: Path, variant: str = "") -> list[str]:
    """Every problem of a local weights folder, one line each (empty when complete).

    Args:
        root: the folder in the diffusers layout above.
        variant: the weights variant (``"fp16"``) or ``""``.
    """
    problems: list[str] = []
    if not (root / "model_index.json").is_file():
        problems.append("model_index.json: missing (is this the model's top folder?)")
    for part, stem in (
        ("transformer", "diffusion_pytorch_model"),
        ("vae", "diffusion_pytorch_model"),
        ("text_encoder", "model"),
    ):
        folder = root / part
        if not folder.is_dir():
            problems.append(f"{part}/: missing")
            continue
        if not (folder / "config.json").is_file():
            problems.append(f"{part}/config.json: missing")
        why = weights_problem(folder, stem, variant, others_glob="*.safetensors*", variant_hint="variant")
        if why is not None:
            problems.append(f"{part}/: {why}")
    tok = root / "tokenizer"
    if not tok.is_dir():
        problems.append("tokenizer/: missing")
    elif not (tok / "tokenizer.json").is_file() and not (tok / "spiece.model").is_file():
        problems.append("tokenizer/: needs tokenizer.json (or spiece.model)")
    if not (root / "scheduler" / "scheduler_config.json").is_file():
        problems.append("scheduler/scheduler_config.json: missing")
    return problems


def resolve_weights(
    spec: ModelSpec, weights: str, variant: str = "", flag: str = "--refine-weights"
) -> tuple[Any, bool]:
    """Where to load from: ``(local folder, True)`` or ``(hub id, False)``.

    Raises:
        RefineWeightsError: a file instead of a folder, an incomplete folder (every missing part
            listed), or a string that is neither a folder nor a hub id.
    """
    hint = spec.download_hint(flag)
    path = Path(weights).expanduser()
    if path.is_dir():
        problems = check_weights_folder(path, variant)
        if problems:
            lines = "\n".join(f"  - {p}" for p in problems)
            raise RefineWeightsError(f"{spec.title} weights folder {path} is incomplete:\n{lines}\n{hint}")
        return path, True
    if path.exists():
        raise RefineWeightsError(f"{flag} {weights}: is a file, not a folder in the diffusers layout\n{hint}")
    if not _HUB_ID.match(weights) or weights.startswith((".", "/", "~")):
        raise RefineWeightsError(f"{flag} {weights}: no such folder (and not a hub id like {spec.hub_id})\n{hint}")
    return weights, False


def _class(module: str, name: str) -> Any:
    import importlib

    return getattr(importlib.import_module(module), name)


class PretrainedSource:
    """The parts of a refinement model, each loaded when asked for, from a folder or a hub id.

    Args:
        spec: the model's classes (:data:`SPECS`).
        weights: a folder or hub id.
        variant: the weights variant or ``""``.
        flag: the command-line flag that names the weights, for messages.

    Raises:
        RefineWeightsError: the folder is incomplete or the string is no folder and no hub id
            (checked here, before any part loads).
    """

    def __init__(self, spec: ModelSpec, weights: str, variant: str = "", flag: str = "--refine-weights") -> None:
        self.spec = spec
        self.variant = variant
        self.flag = flag
        self.root, self.local = resolve_weights(spec, weights, variant, flag)
        self.description = str(self.root)
        self._common: dict[str, Any] = {"local_files_only": True} if self.local else {}

    def _fail(self, part: str, exc: Exception) -> RefineWeightsError:
        where = f"folder {self.root}" if self.local else f"hub id {self.root!r} (the local hub cache, then the hub)"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        return RefineWeightsError(
            f"{self.spec.title} weights: could not load {part}/ from {where}: {first}\n"
            f"{self.spec.download_hint(self.flag)}"
        )

    def _load(self, part: str, cls: Any, dtype: torch.dtype | None, device: torch.device | None) -> Any:
        kwargs: dict[str, Any] = dict(self._common, subfolder=part, use_safetensors=True, variant=self.variant or None)
        if dtype is not None:
            kwargs["torch_dtype" if cls.__module__.startswith("diffusers") else "dtype"] = dtype
        try:
            module = cls.from_pretrained(self.root, **kwargs)
        except (OSError, ValueError) as exc:
            raise self._fail(part, exc) from exc
        return module if device is None else module.to(device)

    def config(self, part: str) -> dict[str, Any]:
        """The JSON config of ``transformer``, ``vae`` or ``scheduler`` (no weights are read)."""
        if part == "scheduler":
            cls = _class("diffusers", "FlowMatchEulerDiscreteScheduler")
        else:
            cls = _class("diffusers", getattr(self.spec, part))
        try:
            return dict(cls.load_config(self.root, subfolder=part, **self._common))
        except (OSError, ValueError) as exc:
            raise self._fail(part, exc) from exc

    def tokenizer(self) -> Any:
        """The text tokenizer (``AutoTokenizer``)."""
        from transformers import AutoTokenizer

        try:
            return AutoTokenizer.from_pretrained(self.root, subfolder="tokenizer", **self._common)
        except (OSError, ValueError) as exc:
            raise self._fail("tokenizer", exc) from exc

    def text_encoder(self, dtype: torch.dtype, device: torch.device) -> Any:
        """The text encoder (umT5-XXL for Wan, T5-XXL for LTX) on ``device`` in ``dtype``."""
        return self._load("text_encoder", _class("transformers", self.spec.text_encoder), dtype, device)

    def transformer(self, dtype: torch.dtype, device: torch.device) -> Any:
        """The denoising transformer on ``device`` in ``dtype``."""
        return self._load("transformer", _class("diffusers", self.spec.transformer), dtype, device)

    def vae(self, dtype: torch.dtype, device: torch.device) -> Any:
        """The video VAE on ``device`` in ``dtype``."""
        return self._load("vae", _class("diffusers", self.spec.vae), dtype, device)
