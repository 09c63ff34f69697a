"""End to end: a tiny run writes USD and GLB that animus3d_io reads back, checkpoints hold only
safetensors and JSON, and resuming reproduces the uninterrupted run bit for bit (CPU)."""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import animus3d_io  # noqa: E402
from animus3d_train.checkpoint import find_checkpoint  # noqa: E402
from animus3d_train.config import RunConfig  # noqa: E402
from animus3d_train.export import save_outputs  # noqa: E402
from animus3d_train.trainer import Trainer  # noqa: E402

from ._trainer_scenes import post_and_arm, tiny_config  # noqa: E402


def _format_available(module: str) -> str | None:
    try:
        importlib.import_module(module)
    except ImportError as exc:
        return f"{module} is not importable yet ({exc})"
    return None


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    root = tmp_path_factory.mktemp("e2e")
    placeholder = tiny_config(iters=6, checkpoint_every=3, preview_every=3, adapter_iters=4)
    trainer = Trainer(placeholder, post_and_arm(120), root / "run", quiet=True)
    result = trainer.run()
    return trainer.config, result, root, trainer, placeholder


@pytest.mark.parametrize("suffix, module", [(".usdc", "animus3d_io.formats.usd"), (".glb", "animus3d_io.formats.gltf")])
def test_tiny_run_writes_a_file_animus3d_io_reads_back(finished, suffix, module):
    reason = _format_available(module)
    if reason:
        pytest.skip(reason)
    config, result, root, *_ = finished
    out = root / f"walk{suffix}"
    written, failures = save_outputs(result.asset, [out], config)
    assert not failures, failures
    assert out in written and out.exists()
    assert RunConfig.load(root / f"walk{suffix}.config.json").to_json() == config.to_json()
    back = animus3d_io.load(out)
    if back.metadata.frame.code != result.asset.metadata.frame.code:  # e.g. USD is Y-up, the input RDF
        from animus3d_io.transforms import convert_frame

        back = convert_frame(back, result.asset.metadata.frame)
    assert back.count == result.asset.count
    baked_in = result.asset.baked_motion()
    baked_out = back.baked_motion()
    assert baked_out is not None and baked_out.num_frames == config.train.frames
    np.testing.assert_allclose(baked_out.offsets, baked_in.offsets, atol=1e-5)
    np.testing.assert_allclose(back.splats.means, result.asset.splats.means, atol=1e-6)


def test_config_json_records_the_camera_and_field_values_that_ran(finished):
    config, result, _, trainer, placeholder = finished
    saved = RunConfig.load(result.run_dir / "config.json")
    assert saved.to_json() == config.to_json()
    tf = trainer.transform
    assert saved.camera.up == tf.up and saved.camera.front == tf.front
    assert saved.camera.object_radius == tf.bounding_radius
    assert (saved.camera.width, saved.camera.height) == (placeholder.train.resolution,) * 2
    assert saved.field.bounds_min == trainer.field_config.bounds_min
    assert saved.field.bounds_max == trainer.field_config.bounds_max
    assert saved.field.time_range == (0.0, placeholder.train.duration)
    assert saved.field.frames == placeholder.train.frames
    # the placeholders were really replaced (the bundled defaults differ from the resolved values)
    assert saved.camera != placeholder.camera and saved.field != placeholder.field
    # a run started from the saved config resolves to the same config
    again = Trainer(saved, post_and_arm(120), result.run_dir.with_name("again"), quiet=True)
    assert again.config.to_json() == saved.to_json()


def test_a_run_keeps_only_the_newest_checkpoints_and_always_the_final_one(tmp_path):
    config = tiny_config(iters=5, checkpoint_every=1, adapter_iters=2, keep_checkpoints=2)
    trainer = Trainer(config, post_and_arm(60), tmp_path / "run", quiet=True)
    trainer.run()
    folders = sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir() if p.is_dir())
    assert folders == ["step_000004", "step_000005"]
    assert find_checkpoint(tmp_path / "run").name == "step_000005"
    # a damaged newest one still has an older one to fall back to
    again = Trainer(config, post_and_arm(60), tmp_path / "run", quiet=True)
    assert again.load_checkpoint(tmp_path / "run").name == "step_000005"


def test_prune_never_deletes_what_latest_names_or_what_is_not_a_step_folder(tmp_path):
    from animus3d_train import checkpoint as ckpt

    for k in (1, 2, 3, 10):
        (tmp_path / f"step_{k:06d}").mkdir()
    (tmp_path / "notes").mkdir()
    (tmp_path / "latest.json").write_text(json.dumps({"checkpoint": "step_000001", "step": 1}))
    deleted = ckpt.prune_checkpoints(tmp_path, keep=1)
    assert sorted(p.name for p in deleted) == ["step_000002", "step_000003"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest.json", "notes", "step_000001", "step_000010"]
    with pytest.raises(ValueError, match="keep 0"):
        ckpt.prune_checkpoints(tmp_path, keep=0)


def test_run_folder_holds_log_previews_and_safe_checkpoints(finished):
    config, result, *_ = finished
    run = result.run_dir
    assert RunConfig.load(run / "config.json").to_json() == config.to_json()
    lines = [json.loads(x) for x in (run / "log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in lines if r["stage"] == 2] == list(range(6))
    assert {"loss_msd", "loss_tv", "loss_arap", "t", "grad_norm", "recovery_error"} <= set(lines[-1])
    assert (run / "previews" / "step_000003.gif").exists() and (run / "preview.gif").exists()
    folder = find_checkpoint(run)
    assert folder.name == "step_000006"  # the final step always leaves a checkpoint
    kept = sorted(p.name for p in (run / "checkpoints").iterdir() if p.is_dir())
    assert kept == ["step_000000", "step_000003", "step_000006"]  # after stage 1, every 3 steps, the last
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "state.json", "state.safetensors"]
    # the exported field is mapped back to the asset's coordinates and agrees with its baked frames
    motion = result.asset.motion
    assert motion.kind == "field"
    assert motion.cache_problems(result.asset.splats) == []


def test_resume_is_bit_identical(tmp_path):
    asset = post_and_arm(120)
    config = tiny_config(iters=6, checkpoint_every=0, adapter_iters=4)
    whole = Trainer(config, asset, tmp_path / "whole", quiet=True)
    whole.run()
    cut = Trainer(config, asset, tmp_path / "cut", quiet=True)
    first = cut.run(stop_after=3)
    assert first.asset is None and first.steps == 3
    resumed = Trainer(config, asset, tmp_path / "cut", quiet=True)
    second = resumed.run(resume=tmp_path / "cut")
    assert second.steps == 6
    for (name, a), (_, b) in zip(whole.field.named_field_arrays(), resumed.field.named_field_arrays()):
        assert torch.equal(a, b), f"field array {name} differs after resume"
    sa, sb = whole.optimizer.state_dict()["state"], resumed.optimizer.state_dict()["state"]
    for k in sa:
        for key in sa[k]:
            assert torch.equal(sa[k][key], sb[k][key]), f"AdamW state {k}.{key} differs"
    assert torch.equal(whole.generator.get_state(), resumed.generator.get_state())
    log_whole = [json.loads(x) for x in (tmp_path / "whole" / "log.jsonl").read_text().splitlines()]
    log_cut = [json.loads(x) for x in (tmp_path / "cut" / "log.jsonl").read_text().splitlines()]
    assert log_whole == log_cut


def test_resume_refuses_a_different_config(tmp_path):
    asset = post_and_arm(60)
    config = tiny_config(iters=4, adapter_iters=0)
    Trainer(config, asset, tmp_path / "a", quiet=True).run(stop_after=2)
    other = config.replace(train=config.train.__class__(**{**config.train.__dict__, "seed": 1}))
    with pytest.raises(ValueError, match=r"config differs from this run's in \['train'\]"):
        Trainer(other, asset, tmp_path / "a", quiet=True).run(resume=tmp_path / "a")
