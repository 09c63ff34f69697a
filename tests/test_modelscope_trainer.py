"""``animus3d animate --prior modelscope`` end to end on a tiny random stack (CPU, no network):
stage 1 fits the LoRA, stage 2 distils motion, resume is bit-identical, the adapter is reused, and
missing weights get one clear message instead of a traceback."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")
pytest.importorskip("peft")

import animus3d_io  # noqa: E402
from animus3d_io.cli.main import main  # noqa: E402
from animus3d_train.config import GuidanceConfig  # noqa: E402
from animus3d_train.priors.lora import load_adapter_file  # noqa: E402
from animus3d_train.priors.modelscope import ModelScopePrior  # noqa: E402
from animus3d_train.priors.testing import write_weights_folder  # noqa: E402
from animus3d_train.trainer import ADAPTER_FILE, Trainer  # noqa: E402

from ._trainer_scenes import post_and_arm, tiny_config  # noqa: E402


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    return write_weights_folder(tmp_path_factory.mktemp("t2v") / "tiny-ms")


@pytest.fixture(scope="module")
def canonical_ply(tmp_path_factory):
    path = tmp_path_factory.mktemp("in") / "post.ply"
    animus3d_io.save(post_and_arm(80), path)
    return path


def _config(weights, **train):
    cfg = tiny_config(iters=4, adapter_iters=3, **train)
    return cfg.replace(
        prior="modelscope",
        prior_options={"weights": str(weights)},
        guidance=GuidanceConfig(prompt="a post bending in the wind", cfg_scale=7.5, inversion_steps=2),
    )


def test_animate_with_the_modelscope_prior_writes_usd_and_glb(tmp_path, weights, canonical_ply, capsys):
    out = tmp_path / "bend.usdc"
    argv = ["animate", str(canonical_ply), "--prompt", "a post bending in the wind", "-o", str(out)]
    argv += ["--also", str(tmp_path / "bend.glb"), "--prior", "modelscope", "--weights", str(weights)]
    argv += ["--iters", "3", "--adapter-iters", "2", "--frames", "4", "--resolution", "32", "--seed", "1"]
    assert main(["--quiet", *argv]) == 0
    printed = capsys.readouterr().out
    assert "prior ModelScope text-to-video" in printed and "static LoRA r=4" in printed
    for path in (out, tmp_path / "bend.glb"):
        back = animus3d_io.load(path)
        assert back.count == 80 and back.motion is not None
        assert back.baked_motion().num_frames == 4
    run = tmp_path / "bend.usdc.run"
    log = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log if r["stage"] == 1] == [0, 1]
    assert [r["step"] for r in log if r["stage"] == 2] == [0, 1, 2]
    assert all(r["loss_diff"] > 0 for r in log if r["stage"] == 1)
    tensors, meta = load_adapter_file(run / ADAPTER_FILE)
    assert meta["static_prompt"] == "a post bending in the wind, standing completely still"
    assert meta["steps"] == 2 and meta["rank"] == 4 and len(tensors) > 0
    saved = json.loads((run / "config.json").read_text())
    assert saved["prior"] == "modelscope" and saved["prior_options"]["weights"] == str(weights)


def test_resume_with_the_modelscope_prior_is_bit_identical(tmp_path, weights):
    asset = post_and_arm(60)
    config = _config(weights)
    whole = Trainer(config, asset, tmp_path / "whole", quiet=True)
    whole.run()
    cut = Trainer(config, asset, tmp_path / "cut", quiet=True)
    assert cut.run(stop_after=2).asset is None
    resumed = Trainer(config, asset, tmp_path / "cut", quiet=True)
    assert isinstance(resumed.prior, ModelScopePrior) and not resumed.prior.static_adapter_ready
    result = resumed.run(resume=tmp_path / "cut")
    assert result.steps == 4 and result.asset is not None
    for (name, a), (_, b) in zip(whole.field.named_field_arrays(), resumed.field.named_field_arrays()):
        assert torch.equal(a, b), f"field array {name} differs after resume"
    for name, value in whole.prior.adapter_state().items():
        assert torch.equal(value, resumed.prior.adapter_state()[name]), f"LoRA tensor {name} differs after resume"
    log_whole = (tmp_path / "whole" / "log.jsonl").read_text()
    assert log_whole == (tmp_path / "cut" / "log.jsonl").read_text()
    assert sum(1 for line in log_whole.splitlines() if '"stage": 1' in line) == 3


def test_a_saved_adapter_skips_stage_1(tmp_path, weights):
    asset = post_and_arm(60)
    config = _config(weights)
    first = Trainer(config, asset, tmp_path / "first", quiet=True)
    first.run()
    adapter = tmp_path / "first" / ADAPTER_FILE
    reuse = config.replace(prior_options={"weights": str(weights), "adapter": str(adapter)})
    second = Trainer(reuse, asset, tmp_path / "second", quiet=True)
    assert second.prior.static_adapter_ready
    second.run()
    log = [json.loads(x) for x in (tmp_path / "second" / "log.jsonl").read_text().splitlines()]
    assert not [r for r in log if r["stage"] == 1] and len([r for r in log if r["stage"] == 2]) == 4
    for name, value in first.prior.adapter_state().items():
        assert torch.equal(value, second.prior.adapter_state()[name])


def test_the_static_text_ablation_needs_no_stage_1(tmp_path, weights):
    config = _config(weights)
    config = config.replace(guidance=dataclasses.replace(config.guidance, static_branch="text"))
    trainer = Trainer(config, post_and_arm(60), tmp_path / "run", quiet=True)
    result = trainer.run()
    assert result.steps == 4 and not trainer.prior.static_adapter_ready
    log = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert not [r for r in log if r["stage"] == 1]
    assert all(torch.equal(p, torch.zeros_like(p)) for n, p in trainer.prior.adapter_state().items() if "lora_B" in n)


@pytest.mark.parametrize(
    "extra, expected",
    [
        (["--weights", "./missing-weights"], "--weights ./missing-weights: no such folder"),
        (["--weights", "{weights}", "--weights-variant", "fp16"], "is incomplete"),
        (["--adapter", "{weights}/nothing.safetensors", "--weights", "{weights}"], "nothing.safetensors: no such file"),
    ],
)
def test_bad_weights_give_one_message_and_exit_2(tmp_path, weights, canonical_ply, capsys, extra, expected):
    extra = [e.replace("{weights}", str(weights)) for e in extra]
    argv = ["--quiet", "animate", str(canonical_ply), "--prompt", "x", "-o", str(tmp_path / "o.usdc"), "--prior"]
    assert main([*argv, "modelscope", *extra]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err


def test_reference_only_flags_and_modelscope_only_flags_are_kept_apart(tmp_path, canonical_ply, capsys):
    argv = ["--quiet", "animate", str(canonical_ply), "--prompt", "x", "-o", str(tmp_path / "o.usdc"), "--weights", "w"]
    assert main(argv) == 2
    assert "belong to --prior modelscope" in capsys.readouterr().err


def test_a_hub_id_offline_is_explained_by_the_command(tmp_path, canonical_ply):
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_HOME=str(tmp_path / "hf"))
    argv = [sys.executable, "-m", "animus3d_io.cli.main", "--quiet", "animate", str(canonical_ply), "--prompt", "x"]
    argv += ["-o", str(tmp_path / "o.usdc"), "--prior", "modelscope", "--weights", "nobody-here/no-such-model"]
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "hub id 'nobody-here/no-such-model'" in proc.stderr and "hf download" in proc.stderr
    assert "Traceback" not in proc.stderr
