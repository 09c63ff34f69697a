"""Random-weight ModelScope stacks for tests and benchmarks: no download, no network.

- :data:`MODELSCOPE_CONFIGS` are the real configs of ``ali-vilab/text-to-video-ms-1.7b``'s
  UNet3D (1.41 B parameters), VAE and text encoder; speed and memory do not depend on the weight
  values, so a random model of this shape times and sizes the real workload.
- :data:`TINY_CONFIGS` are the same architectures a few thousand times smaller, for CPU tests.
- :func:`write_weights_folder` saves a stack in the diffusers folder layout, with a byte-level
  CLIP tokenizer written from scratch (no vocabulary download), so that tests load it through
  exactly the code users run (:func:`~animus3d_train.priors.weights.load_components`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from .weights import T2VComponents, alphas_cumprod_from

SCHEDULER_CONFIG: dict[str, Any] = {
    "_class_name": "DDIMScheduler",
    "beta_start": 0.00085,
    "beta_end": 0.012,
    "beta_schedule": "scaled_linear",
    "clip_sample": False,
    "num_train_timesteps": 1000,
    "prediction_type": "epsilon",
    "set_alpha_to_one": False,
    "steps_offset": 1,
    "trained_betas": None,
}
"""ModelScope T2V's scheduler config (DDIM, scaled_linear β 0.00085–0.012, ε-prediction)."""

MODELSCOPE_CONFIGS: dict[str, dict[str, Any]] = {
    "unet": {
        "act_fn": "silu",
        "attention_head_dim": 64,
        "block_out_channels": [320, 640, 1280, 1280],
        "cross_attention_dim": 1024,
        "down_block_types": ["CrossAttnDownBlock3D", "CrossAttnDownBlock3D", "CrossAttnDownBlock3D", "DownBlock3D"],
        "downsample_padding": 1,
        "in_channels": 4,
        "layers_per_block": 2,
        "mid_block_scale_factor": 1,
        "norm_eps": 1e-05,
        "norm_num_groups": 32,
        "out_channels": 4,
        "sample_size": 32,
        "up_block_types": ["UpBlock3D", "CrossAttnUpBlock3D", "CrossAttnUpBlock3D", "CrossAttnUpBlock3D"],
    },
    "vae": {
        "act_fn": "silu",
        "block_out_channels": [128, 256, 512, 512],
        "down_block_types": ["DownEncoderBlock2D"] * 4,
        "in_channels": 3,
        "latent_channels": 4,
        "layers_per_block": 2,
        "norm_num_groups": 32,
        "out_channels": 3,
        "sample_size": 512,
        "scaling_factor": 0.18215,
        "up_block_types": ["UpDecoderBlock2D"] * 4,
    },
    "text_encoder": {
        "hidden_act": "gelu",
        "hidden_size": 1024,
        "intermediate_size": 4096,
        "layer_norm_eps": 1e-05,
        "max_position_embeddings": 77,
        "num_attention_heads": 16,
        "num_hidden_layers": 23,
        "projection_dim": 512,
    },
}
"""The real component configs of ModelScope T2V (the text encoder's vocabulary size is set by the
tokenizer: 49,408 in the real model)."""

TINY_CONFIGS: dict[str, dict[str, Any]] = {
    "unet": {
        "attention_head_dim": 4,
        "block_out_channels": [8, 16],
        "cross_attention_dim": 16,
        "down_block_types": ["CrossAttnDownBlock3D", "DownBlock3D"],
        "layers_per_block": 1,
        "norm_num_groups": 4,
        "sample_size": 4,
        "up_block_types": ["UpBlock3D", "CrossAttnUpBlock3D"],
    },
    "vae": {
        "block_out_channels": [4, 8, 8, 8],
        "down_block_types": ["DownEncoderBlock2D"] * 4,
        "latent_channels": 4,
        "layers_per_block": 1,
        "norm_num_groups": 4,
        "sample_size": 32,
        "scaling_factor": 0.18215,
        "up_block_types": ["UpDecoderBlock2D"] * 4,
    },
    "text_encoder": {
        "hidden_size": 16,
        "intermediate_size": 32,
        "max_position_embeddings": 77,
        "num_attention_heads": 2,
        "num_hidden_layers": 1,
        "projection_dim": 16,
    },
}
"""The same architectures, ~0.1 M UNet parameters: a UNet call takes milliseconds on a CPU."""

START, END = "<|startoftext|>", "<|endoftext|>"


def _byte_symbols() -> list[str]:
    """The 256 printable stand-ins that byte-level BPE uses for the bytes 0–255, in byte order."""
    keep = set(range(ord("!"), ord("~") + 1)) | set(range(0xA1, 0xAD)) | set(range(0xAE, 0x100))
    symbols, extra = [], 0
    for b in range(256):
        if b in keep:
            symbols.append(chr(b))
        else:
            symbols.append(chr(256 + extra))
            extra += 1
    return symbols


def write_byte_level_tokenizer(folder: Path) -> int:
    """Write a CLIP tokenizer folder (``vocab.json``, ``merges.txt``, ``tokenizer_config.json``)
    whose vocabulary is every byte, alone and word-final, plus the two specials; no merges.

    It tokenizes any text offline, one token per byte. Returns the vocabulary size (514).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    symbols = _byte_symbols()
    vocab = {s: i for i, s in enumerate(symbols)}
    vocab.update({s + "</w>": 256 + i for i, s in enumerate(symbols)})
    vocab[START] = len(vocab)
    vocab[END] = len(vocab)
    (folder / "vocab.json").write_text(json.dumps(vocab, ensure_ascii=False))
    (folder / "merges.txt").write_text("#version: 0.2\n")
    config = {
        "tokenizer_class": "CLIPTokenizer",
        "model_max_length": 77,
        "bos_token": START,
        "eos_token": END,
        "unk_token": END,
        "pad_token": END,
    }
    (folder / "tokenizer_config.json").write_text(json.dumps(config, indent=1))
    return len(vocab)


def random_components(
    configs: dict[str, dict[str, Any]] = TINY_CONFIGS,
    vocab_size: int = 514,
    seed: int = 0,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> dict[str, Any]:
    """UNet3D, VAE and CLIP text model with random weights from ``configs``.

    Args:
        configs: :data:`TINY_CONFIGS` or :data:`MODELSCOPE_CONFIGS`.
        vocab_size: the text model's vocabulary (the tokenizer's size).
        seed: torch seed for the initialisation.
        device: where the parameters are created (``"cuda"`` builds a full-size UNet in seconds).
        dtype: parameter dtype.

    Returns:
        ``{"unet", "vae", "text_encoder"}`` modules.
    """
    from diffusers import AutoencoderKL, UNet3DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel

    torch.manual_seed(seed)
    with torch.device(device):
        unet = UNet3DConditionModel.from_config(configs["unet"])
        vae = AutoencoderKL.from_config(configs["vae"])
        text = CLIPTextConfig(
            vocab_size=vocab_size,
            bos_token_id=vocab_size - 2,
            eos_token_id=vocab_size - 1,
            pad_token_id=vocab_size - 1,
            **configs["text_encoder"],
        )
        text_encoder = CLIPTextModel(text)
    if dtype != torch.float32:
        unet, vae = unet.to(dtype), vae.to(dtype)
    return {"unet": unet, "vae": vae, "text_encoder": text_encoder}


def write_weights_folder(
    root: Path,
    configs: dict[str, dict[str, Any]] = TINY_CONFIGS,
    seed: int = 0,
    skip: tuple[str, ...] = (),
) -> Path:
    """Save a random stack in the diffusers layout of ``ali-vilab/text-to-video-ms-1.7b``.

    Args:
        root: the folder to write (``model_index.json``, ``unet/``, ``vae/``, ``text_encoder/``,
            ``tokenizer/``, ``scheduler/``).
        configs: component configs.
        seed: initialisation seed.
        skip: parts not to write (tests of incomplete folders).

    Returns:
        ``root``.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    vocab_size = write_byte_level_tokenizer(root / "tokenizer") if "tokenizer" not in skip else 514
    parts = random_components(configs, vocab_size=vocab_size, seed=seed)
    for name, module in parts.items():
        if name not in skip:
            module.save_pretrained(root / name, safe_serialization=True)
    if "scheduler" not in skip:
        (root / "scheduler").mkdir(exist_ok=True)
        (root / "scheduler" / "scheduler_config.json").write_text(json.dumps(SCHEDULER_CONFIG, indent=1))
    if "model_index" not in skip:
        index = {
            "_class_name": "TextToVideoSDPipeline",
            "scheduler": ["diffusers", "DDIMScheduler"],
            "text_encoder": ["transformers", "CLIPTextModel"],
            "tokenizer": ["transformers", "CLIPTokenizer"],
            "unet": ["diffusers", "UNet3DConditionModel"],
            "vae": ["diffusers", "AutoencoderKL"],
        }
        (root / "model_index.json").write_text(json.dumps(index, indent=1))
    return root


def components_in_memory(
    configs: dict[str, dict[str, Any]] = TINY_CONFIGS,
    tokenizer_folder: Path | None = None,
    seed: int = 0,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
) -> T2VComponents:
    """A random stack as :class:`~animus3d_train.priors.weights.T2VComponents`, without a folder
    for the weights (benchmarks of the full-size model: 2.8 GB need not go through the disk).

    Args:
        configs: component configs.
        tokenizer_folder: where to write the byte-level tokenizer (a temporary folder if None).
        seed: initialisation seed.
        device: where the parameters are created.
        dtype: UNet and VAE dtype.
    """
    import tempfile

    from transformers import CLIPTokenizer

    folder = Path(tokenizer_folder) if tokenizer_folder is not None else Path(tempfile.mkdtemp()) / "tokenizer"
    vocab_size = write_byte_level_tokenizer(folder)
    tokenizer = CLIPTokenizer.from_pretrained(folder)
    parts = random_components(configs, vocab_size=vocab_size, seed=seed, device=device, dtype=dtype)
    alphas = alphas_cumprod_from(SCHEDULER_CONFIG, "scheduler")
    return T2VComponents(
        parts["unet"], parts["vae"], parts["text_encoder"], tokenizer, dict(SCHEDULER_CONFIG), alphas, "random weights"
    )
