"""The ModelScope text-to-video prior on a tiny random stack (CPU, no network).

The stack is written in the diffusers folder layout by ``animus3d_train.priors.testing`` and loaded
through the same code users run (``priors.weights.load_components``).
"""

from __future__ import annotations

import copy
import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")
pytest.importorskip("peft")

from animus3d_train.priors.base import PriorCondition, ddim_alphas_cumprod  # noqa: E402
from animus3d_train.priors.config import ModelScopePriorConfig, prior_config  # noqa: E402
from animus3d_train.priors.lora import load_adapter_file, save_adapter_file  # noqa: E402
from animus3d_train.priors.modelscope import ModelScopePrior, build  # noqa: E402
from animus3d_train.priors.testing import write_weights_folder  # noqa: E402
from animus3d_train.priors.weights import PriorWeightsError, load_components  # noqa: E402

DYNAMIC = "a walking giraffe"
STATIC = "a giraffe, standing completely still"


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return write_weights_folder(tmp_path_factory.mktemp("t2v") / "tiny-ms")


def _prior(weights, **options) -> ModelScopePrior:
    return build(ModelScopePriorConfig(weights=str(weights), **options), "cpu", [DYNAMIC, STATIC])


def _randomise_lora(prior: ModelScopePrior, seed: int = 1, scale: float = 0.5) -> None:
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in prior.adapter.parameters():
            p.copy_(torch.randn(p.shape, generator=g) * scale)


def _latents(seed: int = 0, b: int = 1) -> torch.Tensor:
    return torch.randn((b, 4, 4, 4, 4), generator=torch.Generator().manual_seed(seed))


def _static_sampler(seed: int = 3):
    video = torch.rand((1, 4, 32, 32, 3), generator=torch.Generator().manual_seed(seed))
    return lambda generator: (video, None)


# ---------------------------------------------------------------------------- loading


def test_folder_loads_through_the_real_path(weights):
    parts = load_components(str(weights))
    assert type(parts.unet).__name__ == "UNet3DConditionModel"
    assert type(parts.vae).__name__ == "AutoencoderKL"
    assert type(parts.text_encoder).__name__ == "CLIPTextModel"
    assert type(parts.tokenizer).__name__ == "CLIPTokenizer"
    assert parts.source == str(weights)
    prior = ModelScopePrior(parts, ModelScopePriorConfig(weights=str(weights)), "cpu", [DYNAMIC])
    assert "ModelScope text-to-video" in prior.describe() and "r=4" in prior.describe()


def test_noise_schedule_comes_from_the_scheduler_config_and_equals_modelscope(weights):
    from diffusers import DDIMScheduler

    prior = _prior(weights)
    assert prior.alphas_cumprod.dtype == torch.float64
    assert torch.equal(prior.alphas_cumprod, ddim_alphas_cumprod())
    theirs = DDIMScheduler.from_pretrained(weights, subfolder="scheduler").alphas_cumprod.double()
    torch.testing.assert_close(prior.alphas_cumprod, theirs, atol=1e-6, rtol=0)


def test_a_changed_scheduler_config_changes_the_schedule(tmp_path, weights):
    import shutil

    folder = tmp_path / "w"
    shutil.copytree(weights, folder)
    cfg_path = folder / "scheduler" / "scheduler_config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg.update(beta_schedule="linear", beta_start=0.0001, beta_end=0.02)
    cfg_path.write_text(json.dumps(cfg))
    acp = load_components(str(folder)).alphas_cumprod
    expected = torch.cumprod(1 - torch.linspace(0.0001, 0.02, 1000, dtype=torch.float64), 0)
    assert torch.equal(acp, expected) and not torch.allclose(acp, ddim_alphas_cumprod())
    cfg.update(prediction_type="v_prediction")
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="prediction_type 'v_prediction'"):
        load_components(str(folder))


def test_tokenizer_works_offline_and_prompts_are_encoded_once(weights):
    prior = _prior(weights)
    e_dyn, e_static, e_empty = (prior.embedding(p) for p in (DYNAMIC, STATIC, ""))
    assert e_dyn.shape == (1, 77, 16)
    assert not torch.equal(e_dyn, e_static) and not torch.equal(e_dyn, e_empty)
    assert prior.embedding(DYNAMIC) is e_dyn  # kept, not recomputed
    assert next(prior.text_encoder.parameters()).device.type == "cpu"


# ---------------------------------------------------------------------------- missing weights


@pytest.mark.parametrize(
    "skip, expected",
    [
        ("unet", r"unet/: missing"),
        ("vae", r"vae/: missing"),
        ("text_encoder", r"text_encoder/: missing"),
        ("tokenizer", r"tokenizer/: missing"),
        ("scheduler", r"scheduler/scheduler_config.json: missing"),
        ("model_index", r"model_index.json: missing"),
    ],
)
def test_an_incomplete_folder_names_every_missing_part(tmp_path, skip, expected):
    folder = write_weights_folder(tmp_path / "w", skip=(skip,))
    with pytest.raises(PriorWeightsError, match=expected) as info:
        load_components(str(folder))
    message = str(info.value)
    assert str(folder) in message and "is incomplete" in message and "hf download" in message


def test_pickle_only_weights_are_refused_with_the_reason(tmp_path, weights):
    import shutil

    folder = tmp_path / "w"
    shutil.copytree(weights, folder)
    st = folder / "unet" / "diffusion_pytorch_model.safetensors"
    st.rename(st.with_suffix(".bin"))
    with pytest.raises(PriorWeightsError, match=r"unet/: no diffusion_pytorch_model.safetensors, only PyTorch pickle"):
        load_components(str(folder))


def test_a_variant_folder_hints_at_the_variant_flag(tmp_path, weights):
    import shutil

    folder = tmp_path / "w"
    shutil.copytree(weights, folder)
    st = folder / "vae" / "diffusion_pytorch_model.safetensors"
    st.rename(folder / "vae" / "diffusion_pytorch_model.fp16.safetensors")
    with pytest.raises(PriorWeightsError, match=r"vae/: .*found diffusion_pytorch_model.fp16.safetensors.*variant"):
        load_components(str(folder))


@pytest.mark.parametrize(
    "weights_arg, expected",
    [
        ("./no/such/folder", r"--weights ./no/such/folder: no such folder"),
        ("not a hub id", r"no such folder \(and not a hub id"),
    ],
)
def test_a_missing_path_is_named(weights_arg, expected):
    with pytest.raises(PriorWeightsError, match=expected):
        load_components(weights_arg)


def test_a_file_is_not_a_weights_folder(tmp_path):
    f = tmp_path / "model.safetensors"
    f.write_bytes(b"x")
    with pytest.raises(PriorWeightsError, match="is a file, not a folder"):
        load_components(str(f))


def test_a_hub_id_without_network_or_cache_gets_one_clear_message(tmp_path, monkeypatch):
    import huggingface_hub.constants

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    with pytest.raises(PriorWeightsError) as info:
        load_components("nobody-here/no-such-model")
    message = str(info.value)
    assert "hub id 'nobody-here/no-such-model'" in message and "--weights" in message and "hf download" in message


# ---------------------------------------------------------------------------- encoding


def test_encode_is_the_scaled_vae_mean_and_differentiable(weights):
    prior = _prior(weights)
    video = torch.rand((2, 3, 32, 32, 3), generator=torch.Generator().manual_seed(0), requires_grad=True)
    z = prior.encode(video)
    assert z.shape == (2, 4, 3, 4, 4) and z.dtype == torch.float32
    frames = video.detach().permute(0, 1, 4, 2, 3).reshape(6, 3, 32, 32) * 2 - 1
    with torch.no_grad():
        manual = prior.vae.encode(frames).latent_dist.mean * 0.18215
    torch.testing.assert_close(z.detach()[1, :, 2], manual[5], atol=1e-6, rtol=0)
    (z * torch.arange(z.numel()).reshape(z.shape)).sum().backward()
    grad = video.grad.clone()
    assert grad.abs().sum() > 0
    chunked = _prior(weights, vae_chunk=1, vae_checkpoint=True)
    v2 = video.detach().clone().requires_grad_(True)
    z2 = chunked.encode(v2)
    torch.testing.assert_close(z2, z.detach(), atol=1e-5, rtol=1e-5)
    (z2 * torch.arange(z2.numel()).reshape(z2.shape)).sum().backward()
    torch.testing.assert_close(v2.grad, grad, atol=1e-4, rtol=1e-4)


def test_a_static_video_is_encoded_once_and_expanded(weights):
    prior = _prior(weights)
    frame = torch.rand((2, 1, 32, 32, 3), generator=torch.Generator().manual_seed(4))
    calls = []
    prior.vae.encoder.register_forward_pre_hook(lambda m, a: calls.append(a[0].shape[0]))
    expanded = prior.encode(frame.expand(-1, 5, -1, -1, -1))
    assert calls == [2]  # one frame of each of the 2 videos, not 10 frames
    full = prior.encode(frame.expand(-1, 5, -1, -1, -1).contiguous())
    assert expanded.shape == full.shape == (2, 4, 5, 4, 4)
    torch.testing.assert_close(expanded, full, atol=1e-6, rtol=0)


def test_encode_refuses_sizes_the_vae_cannot_take(weights):
    prior = _prior(weights)
    with pytest.raises(ValueError, match=r"frame size 30×32: must be a multiple of 8"):
        prior.encode(torch.rand(1, 2, 30, 32, 3))
    with pytest.raises(ValueError, match=r"video shape \(1, 2, 32, 32\)"):
        prior.encode(torch.rand(1, 2, 32, 32))


# ---------------------------------------------------------------------------- LoRA and the UNet calls


def test_adapter_off_equals_the_base_model_exactly(weights):
    # frozen like the prior's own UNet: CPU kernels may differ in the last bit with requires_grad
    base = copy.deepcopy(load_components(str(weights)).unet).eval().requires_grad_(False)
    prior = _prior(weights)
    _randomise_lora(prior)
    x, t = _latents(), torch.tensor([400])
    text = prior.embedding(DYNAMIC)
    with torch.no_grad():
        expected = base(x, t, encoder_hidden_states=text).sample
    dynamic = prior.eps(x, t, PriorCondition(DYNAMIC, 1.0, "dynamic"))
    static_text = prior.eps(x, t, PriorCondition(DYNAMIC, 1.0, "static", "text"))
    static_lora = prior.eps(x, t, PriorCondition(DYNAMIC, 1.0, "static", "lora"))
    assert torch.equal(dynamic, expected)
    assert torch.equal(static_text, expected)  # the text ablation is the base model with c'
    assert (static_lora - expected).abs().max() > 1e-3  # the adapter does something when on


def test_one_batched_call_equals_one_call_per_branch_and_cfg_half(weights):
    batched, separate = _prior(weights), _prior(weights, batch_branches=False)
    for p in (batched, separate):
        _randomise_lora(p)
    x_d, x_s, t = _latents(0, 2), _latents(1, 2), torch.tensor([300, 300])
    requests = [
        (x_d, t, PriorCondition(DYNAMIC, 7.5, "dynamic")),
        (x_s, t, PriorCondition(STATIC, 7.5, "static", "lora")),
        (x_s, t, PriorCondition(STATIC, 1.0, "static", "text")),
    ]
    calls = []
    batched.unet.register_forward_pre_hook(lambda m, a: calls.append(a[0].shape[0]))
    out_b = batched.eps_many(requests)
    out_s = separate.eps_many(requests)
    assert calls == [2 + 2 + 2 + 2 + 2]  # one UNet call: (uncond, cond) × 2 branches + the text one
    for a, b in zip(out_b, out_s):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    one = separate.eps(x_s, t, PriorCondition(STATIC, 7.5, "static", "lora"))
    torch.testing.assert_close(out_b[1], one, atol=1e-5, rtol=1e-5)


def test_cfg_is_uncond_plus_scale_times_the_difference(weights):
    prior = _prior(weights)
    x, t = _latents(), torch.tensor([700])
    c = prior.eps(x, t, PriorCondition(DYNAMIC, 1.0, "dynamic"))
    u = prior.eps(x, t, PriorCondition("", 1.0, "dynamic"))
    g = prior.eps(x, t, PriorCondition(DYNAMIC, 7.5, "dynamic"))
    torch.testing.assert_close(g, u + 7.5 * (c - u), atol=1e-5, rtol=1e-5)


def test_lora_covers_spatial_and_temporal_attention(weights):
    prior = _prior(weights)
    names = prior.adapter.names
    assert any(".temp_attentions." in n for n in names) and any(".attentions." in n for n in names)
    assert any(n.startswith("transformer_in.") for n in names)
    assert {n.split(".lora_")[0].rsplit(".", 1)[-1] for n in names} == {"to_q", "to_k", "to_v", "0"}
    assert all(p.dtype == torch.float32 for p in prior.adapter.parameters())


def test_only_lora_parameters_get_gradients_and_the_base_stays_bit_identical(weights):
    prior = _prior(weights)
    before = {k: v.clone() for k, v in prior.unet.state_dict().items() if "lora_" not in k}
    lora_before = [p.clone() for p in prior.adapter.parameters()]
    seen = []

    def log(step, terms):
        seen.append({n for n, p in prior.unet.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0})

    losses = prior.fit_static_adapter(
        _static_sampler(), PriorCondition(STATIC, 1.0, "static"), 3, 1e-3, torch.Generator().manual_seed(0), log
    )
    assert len(losses) == 3 and all(loss > 0 for loss in losses)
    assert seen and all(names and names <= set(prior.adapter.names) for names in seen)
    after = {k: v for k, v in prior.unet.state_dict().items() if "lora_" not in k}
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert any(not torch.equal(a, b) for a, b in zip(lora_before, prior.adapter.parameters()))
    assert all(not p.requires_grad for p in prior.unet.parameters())
    assert prior.static_adapter_ready


def test_stage1_lowers_the_diffusion_loss_on_a_fixed_batch(weights):
    prior = _prior(weights, adapter_uncond_prob=0.0)
    video, _ = _static_sampler()(None)
    with torch.no_grad():
        x0 = prior.encode(video).expand(8, -1, -1, -1, -1)
    g = torch.Generator().manual_seed(5)
    t = torch.randint(20, 980, (8,), generator=g)
    noise = torch.randn(x0.shape, generator=g)
    with torch.no_grad():
        before = float(prior.adapter_loss(x0, t, noise, STATIC))
    prior.fit_static_adapter(
        _static_sampler(), PriorCondition(STATIC, 1.0, "static"), 60, 1e-2, torch.Generator().manual_seed(0)
    )
    with torch.no_grad():
        after = float(prior.adapter_loss(x0, t, noise, STATIC))
    assert after < 0.9 * before, (before, after)


def test_a_saved_adapter_reloads_to_identical_outputs(tmp_path, weights):
    prior = _prior(weights)
    _randomise_lora(prior)
    path = save_adapter_file(tmp_path / "static_adapter.safetensors", prior.adapter_state(), prior.adapter_metadata())
    _, meta = load_adapter_file(path)
    assert meta["rank"] == 4 and meta["unet_config_digest"] == prior.unet_digest
    again = _prior(weights, adapter=str(path))
    assert again.static_adapter_ready
    x, t = _latents(), torch.tensor([250])
    cond = PriorCondition(STATIC, 7.5, "static", "lora")
    assert torch.equal(prior.eps(x, t, cond), again.eps(x, t, cond))


def test_an_adapter_of_another_shape_or_model_is_refused(tmp_path, weights):
    prior = _prior(weights)
    path = save_adapter_file(tmp_path / "a.safetensors", prior.adapter_state(), prior.adapter_metadata())
    with pytest.raises(ValueError, match=r"rank 4, but this prior uses 8"):
        _prior(weights, adapter=str(path), lora_rank=8)
    meta = {**prior.adapter_metadata(), "unet_config_digest": "0123456789abcdef"}
    other = save_adapter_file(tmp_path / "b.safetensors", prior.adapter_state(), meta)
    with pytest.raises(ValueError, match=r"trained for a UNet with config digest '0123456789abcdef'"):
        _prior(weights, adapter=str(other))
    with pytest.raises(FileNotFoundError, match=r"no such file"):
        _prior(weights, adapter=str(tmp_path / "missing.safetensors"))
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(1)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(ValueError, match=r"format None, expected 'animus3d.static_adapter'"):
        _prior(weights, adapter=str(tmp_path / "plain.safetensors"))
    (tmp_path / "junk.safetensors").write_bytes(b"\xff" * 16)
    with pytest.raises(ValueError, match=r"junk.safetensors: not a readable safetensors file"):
        _prior(weights, adapter=str(tmp_path / "junk.safetensors"))


# ---------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    "options, expected",
    [
        ({"lora_rnak": 4}, r"unknown options \['lora_rnak'\]; valid options: weights, variant"),
        ({"lora_rank": "four"}, r"lora_rank='four': expected an integer"),
        ({"batch_branches": "maybe"}, r"batch_branches='maybe': expected a boolean: true/false"),
        ({"dtype": "fp8"}, r"dtype 'fp8': must be one of"),
        ({"adapter_t_range": [0.9, 0.1]}, r"adapter_t_range \(0.9, 0.1\): need 0 ≤ low < high ≤ 1"),
    ],
)
def test_bad_prior_options_are_refused_with_the_valid_ones(options, expected):
    with pytest.raises(ValueError, match=expected):
        prior_config("modelscope", options)


def test_string_options_from_the_command_line_are_typed():
    cfg = prior_config("modelscope", {"batch_branches": "false", "lora_rank": "8", "adapter_t_range": "0.1,0.5"})
    assert cfg.batch_branches is False and cfg.lora_rank == 8 and cfg.adapter_t_range == (0.1, 0.5)
