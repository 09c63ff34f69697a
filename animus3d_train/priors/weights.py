"""Finding and loading the text-to-video components from the diffusers folder layout.

ModelScope text-to-video (``ali-vilab/text-to-video-ms-1.7b``) is loaded as components, not as
diffusers' deprecated ``TextToVideoSDPipeline``::

    <root>/model_index.json
    <root>/unet/          config.json + diffusion_pytorch_model[.<variant>].safetensors
    <root>/vae/           config.json + diffusion_pytorch_model[.<variant>].safetensors
    <root>/text_encoder/  config.json + model[.<variant>].safetensors
    <root>/tokenizer/     vocab.json + merges.txt, or tokenizer.json
    <root>/scheduler/     scheduler_config.json

A local folder is checked part by part before anything is loaded and then loaded with
``local_files_only=True`` (no network). Any other string is a hub id, passed to diffusers as is, so
it works wherever the user has network or a hub cache. Only safetensors are loaded: PyTorch
``.bin`` files are pickles, which can run code.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from .base import ddim_alphas_cumprod
from .config import MODELSCOPE_HUB_ID

DOWNLOAD_HINT = (
    "Download the model once where there is network, e.g.\n"
    f"    hf download {MODELSCOPE_HUB_ID} --local-dir ./text-to-video-ms-1.7b\n"
    "(or huggingface-cli download …), then pass the folder: --weights ./text-to-video-ms-1.7b"
)

_HUB_ID = re.compile(r"^[A-Za-z0-9][\w.\-]*/[\w.\-]+$")


class PriorWeightsError(FileNotFoundError):
    """The video model's weights could not be found or are incomplete; the message says where we
    looked and how to get them."""


@dataclass
class T2VComponents:
    """The loaded parts of a text-to-video model.

    Attributes:
        unet: ``UNet3DConditionModel``; input ``(B, 4, T, h, w)``.
        vae: ``AutoencoderKL`` (2-D; frames are folded into the batch).
        text_encoder: ``CLIPTextModel``.
        tokenizer: ``CLIPTokenizer``.
        scheduler_config: the scheduler's config dict.
        alphas_cumprod: ``[num_train_timesteps]`` float64 ᾱ_t from the scheduler config.
        source: where the components came from (folder or hub id), for messages and provenance.
    """

    unet: Any
    vae: Any
    text_encoder: Any
    tokenizer: Any
    scheduler_config: dict[str, Any]
    alphas_cumprod: torch.Tensor
    source: str


def _weight_names(stem: str, variant: str) -> list[str]:
    name = f"{stem}.{variant}.safetensors" if variant else f"{stem}.safetensors"
    index = f"{stem}.safetensors.index.{variant}.json" if variant else f"{stem}.safetensors.index.json"
    return [name, index]


def weights_problem(
    folder: Path,
    stem: str,
    variant: str,
    *,
    others_glob: str = "*.safetensors",
    variant_hint: str = "--weights-variant",
) -> str | None:
    """Why ``folder`` lacks the safetensors weights ``stem`` (of ``variant``), or None when they are there.

    Names pickle-only folders (refused: a pickle can run code) and other variants found (``others_glob``,
    after ``stem``), with ``variant_hint`` as the option to pass. Shared by the prior's and stage 3's checks.
    """
    names = _weight_names(stem, variant)
    if any((folder / n).is_file() for n in names):
        return None
    pickles = sorted(p.name for p in folder.glob(f"{stem}*.bin"))
    others = sorted(p.name for p in folder.glob(f"{stem}{others_glob}"))
    if pickles and not others:
        return (
            f"no {names[0]}, only PyTorch pickle weights ({', '.join(pickles)}); animus3d loads safetensors only "
            "(a pickle can run code): download the .safetensors files of the model"
        )
    if others:
        return f"no {names[0]} (found {', '.join(others)}: pass the matching {variant_hint}, e.g. fp16)"
    return f"no {names[0]}"


def check_weights_folder(root: Path, variant: str = "") -> list[str]:
    """Every problem of a local weights folder, one line each (empty when complete).

    Args:
        root: the folder in the diffusers layout.
        variant: the weights variant (``"fp16"``) or ``""``.
    """
    problems: list[str] = []
    if not (root / "model_index.json").is_file():
        problems.append("model_index.json: missing (is this the model's top folder?)")
    for part, stem in (
        ("unet", "diffusion_pytorch_model"),
        ("vae", "diffusion_pytorch_model"),
        ("text_encoder", "model"),
    ):
        folder = root / part
        if not folder.is_dir():
            problems.append(f"{part}/: missing")
            continue
        if not (folder / "config.json").is_file():
            problems.append(f"{part}/config.json: missing")
        why = weights_problem(folder, stem, variant)
        if why is not None:
            problems.append(f"{part}/: {why}")
    tok = root / "tokenizer"
    if not tok.is_dir():
        problems.append("tokenizer/: missing")
    elif not (tok / "tokenizer.json").is_file() and not (
        (tok / "vocab.json").is_file() and (tok / "merges.txt").is_file()
    ):
        problems.append("tokenizer/: needs vocab.json and merges.txt (or tokenizer.json)")
    if not (root / "scheduler" / "scheduler_config.json").is_file():
        problems.append("scheduler/scheduler_config.json: missing")
    return problems


def resolve_weights(weights: str, variant: str = "") -> tuple[str | Path, bool]:
    """Where to load from: ``(local folder, True)`` or ``(hub id, False)``.

    Raises:
        PriorWeightsError: a path that is not a folder, or an incomplete folder (every missing
            part listed), or a string that is neither a folder nor a hub id.
    """
    path = Path(weights).expanduser()
    if path.is_dir():
        problems = check_weights_folder(path, variant)
        if problems:
            lines = "\n".join(f"  - {p}" for p in problems)
            raise PriorWeightsError(f"text-to-video weights folder {path} is incomplete:\n{lines}\n{DOWNLOAD_HINT}")
        return path, True
    if path.exists():
        raise PriorWeightsError(
            f"--weights {weights}: is a file, not a folder in the diffusers layout\n{DOWNLOAD_HINT}"
        )
    if not _HUB_ID.match(weights) or weights.startswith((".", "/", "~")):
        raise PriorWeightsError(
            f"--weights {weights}: no such folder (and not a hub id like {MODELSCOPE_HUB_ID})\n{DOWNLOAD_HINT}"
        )
    return weights, False


def alphas_cumprod_from(scheduler_config: dict[str, Any], where: str) -> torch.Tensor:
    """``[num_train_timesteps]`` float64 ᾱ_t of a DDPM/DDIM scheduler config.

    ``scaled_linear`` and ``linear`` are computed in float64 from the config's β range
    (ModelScope's is scaled_linear 0.00085–0.012 over 1000 steps, which gives exactly
    :func:`~animus3d_train.priors.base.ddim_alphas_cumprod`); explicit ``trained_betas`` are used
    as given.

    Raises:
        ValueError: a prediction type other than ε, or an unknown β schedule.
    """
    prediction = scheduler_config.get("prediction_type", "epsilon")
    if prediction != "epsilon":
        raise ValueError(f"{where}: prediction_type {prediction!r}: the MSD prior needs an ε-prediction model")
    n = int(scheduler_config.get("num_train_timesteps", 1000))
    lo = float(scheduler_config.get("beta_start", 0.0001))
    hi = float(scheduler_config.get("beta_end", 0.02))
    trained = scheduler_config.get("trained_betas")
    schedule = scheduler_config.get("beta_schedule", "linear")
    if trained is not None:
        betas = torch.tensor(trained, dtype=torch.float64)
        return torch.cumprod(1.0 - betas, dim=0)
    if schedule == "scaled_linear":
        return ddim_alphas_cumprod(n, lo, hi)
    if schedule == "linear":
        betas = torch.linspace(lo, hi, n, dtype=torch.float64)
        return torch.cumprod(1.0 - betas, dim=0)
    raise ValueError(f"{where}: beta_schedule {schedule!r}: supported are scaled_linear and linear")


def config_digest(config: dict[str, Any]) -> str:
    """A short SHA-256 of a model config (keys starting with ``_`` ignored), to tie adapters to models."""
    clean = {k: v for k, v in dict(config).items() if not str(k).startswith("_")}
    return hashlib.sha256(json.dumps(clean, sort_keys=True, default=str).encode()).hexdigest()[:16]


def load_components(weights: str, variant: str = "", dtype: torch.dtype = torch.float32) -> T2VComponents:
    """Load UNet, VAE, text encoder, tokenizer and scheduler config from a folder or hub id.

    Args:
        weights: a folder in the diffusers layout, or a hub id.
        variant: weights variant (``"fp16"``) or ``""``.
        dtype: dtype of the UNet and VAE (the text encoder loads in float32; it runs once).

    Raises:
        PriorWeightsError: nothing usable found; the message says where it looked.
    """
    from diffusers import AutoencoderKL, DDIMScheduler, UNet3DConditionModel
    from transformers import CLIPTextModel, CLIPTokenizer

    source, local = resolve_weights(weights, variant)
    common: dict[str, Any] = {"local_files_only": True} if local else {}
    kw = dict(common, use_safetensors=True, variant=variant or None)
    part = "scheduler"
    try:
        scheduler_config = dict(DDIMScheduler.load_config(source, subfolder="scheduler", **common))
        part = "unet"
        unet = UNet3DConditionModel.from_pretrained(source, subfolder="unet", torch_dtype=dtype, **kw)
        part = "vae"
        vae = AutoencoderKL.from_pretrained(source, subfolder="vae", torch_dtype=dtype, **kw)
        part = "text_encoder"
        text_encoder = CLIPTextModel.from_pretrained(source, subfolder="text_encoder", **kw)
        part = "tokenizer"
        tokenizer = CLIPTokenizer.from_pretrained(source, subfolder="tokenizer", **common)
    except (OSError, ValueError) as exc:
        where = f"folder {source}" if local else f"hub id {source!r} (the local hub cache, then the hub)"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PriorWeightsError(
            f"text-to-video weights: could not load {part}/ from {where}: {first}\n{DOWNLOAD_HINT}"
        ) from exc
    alphas = alphas_cumprod_from(scheduler_config, f"{source}/scheduler/scheduler_config.json")
    return T2VComponents(unet, vae, text_encoder, tokenizer, scheduler_config, alphas, str(source))
