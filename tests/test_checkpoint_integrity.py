"""Resume verifies checkpoints: file digests, tensor dtypes and shapes, ``latest.json`` confined to
the run folder, a fallback to the previous good checkpoint, and one error type for every failure."""

from __future__ import annotations

import json
import shutil

import pytest

torch = pytest.importorskip("torch")

from safetensors.torch import load_file, save_file  # noqa: E402

from animus3d_io.errors import Animus3DError  # noqa: E402
from animus3d_train import checkpoint as ckpt  # noqa: E402
from animus3d_train.trainer import Trainer  # noqa: E402

from ._trainer_scenes import post_and_arm, tiny_config  # noqa: E402

CONFIG = tiny_config(iters=4, checkpoint_every=1, adapter_iters=0)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    run = tmp_path_factory.mktemp("integrity") / "run"
    Trainer(CONFIG, post_and_arm(60), run, quiet=True).run(stop_after=2)
    return run


@pytest.fixture
def run(pristine, tmp_path):
    dst = tmp_path / "run"
    shutil.copytree(pristine, dst)
    for p in (dst / "checkpoints").iterdir():  # keep only the newest checkpoint (no fallback)
        if p.is_dir() and p.name != "step_000002":
            shutil.rmtree(p)
    return dst


def _resume(run):
    return Trainer(CONFIG, post_and_arm(60), run, quiet=True).load_checkpoint(run)


def _reseal(folder):
    """Recompute state.json's digests, as if the damage had been written by the trainer."""
    body = json.loads((folder / "state.json").read_text())
    ckpt.seal_state(folder, body)


def _rewrite_tensors(folder, change, reseal=True):
    tensors = load_file(str(folder / "state.safetensors"))
    change(tensors)
    save_file(tensors, str(folder / "state.safetensors"))
    if reseal:
        _reseal(folder)


def flip_byte(folder):
    path = folder / "state.safetensors"
    data = bytearray(path.read_bytes())
    data[-5] ^= 0x10
    path.write_bytes(bytes(data))


def truncate(folder):
    path = folder / "state.safetensors"
    path.write_bytes(path.read_bytes()[:100])


def as_int32(folder):
    _rewrite_tensors(
        folder,
        lambda t: t.update({"field.head.dpos.0.weight": t["field.head.dpos.0.weight"].to(torch.int32)}),
        reseal=False,
    )


def as_int32_resealed(folder):
    _rewrite_tensors(
        folder, lambda t: t.update({"field.head.dpos.0.weight": t["field.head.dpos.0.weight"].to(torch.int32)})
    )


def missing_tensor(folder):
    _rewrite_tensors(folder, lambda t: t.pop("field.head.dpos.0.weight"))


def wrong_shape(folder):
    _rewrite_tensors(folder, lambda t: t.update({"optim.0.exp_avg": t["optim.0.exp_avg"].reshape(-1)}))


def bad_json(folder):
    (folder / "state.json").write_text('{"step": 2,')


def edited_json(folder):
    body = json.loads((folder / "state.json").read_text())
    body["step"] = 3
    (folder / "state.json").write_text(json.dumps(body))


def edited_config(folder):
    (folder / "config.json").write_text((folder / "config.json").read_text().replace("1", "2", 1))


CORRUPTIONS = [
    (flip_byte, r"state\.safetensors: sha256 mismatch: recorded [0-9a-f]{64}, found [0-9a-f]{64}"),
    (truncate, r"state\.safetensors: sha256 mismatch"),
    (as_int32, r"state\.safetensors: sha256 mismatch"),
    (as_int32_resealed, r"tensor 'field\.head\.dpos\.0\.weight': expected float32 \[.*\], found int32 \["),
    (missing_tensor, r"tensor 'field\.head\.dpos\.0\.weight' missing \(expected float32"),
    (wrong_shape, r"tensor 'optim\.0\.exp_avg': expected float32 \[\d+, \d+.*\], found float32 \[\d+\]"),
    (bad_json, r"state\.json: not valid JSON"),
    (edited_json, r"state\.json: sha256 mismatch"),
    (edited_config, r"config\.json: sha256 mismatch"),
]


@pytest.mark.parametrize("damage, message", CORRUPTIONS, ids=[d.__name__ for d, _ in CORRUPTIONS])
def test_a_damaged_checkpoint_is_refused_with_a_located_error(run, damage, message):
    damage(run / "checkpoints" / "step_000002")
    with pytest.raises(ckpt.CheckpointError, match=message) as info:
        _resume(run)
    assert isinstance(info.value, Animus3DError) and isinstance(info.value, ValueError)
    assert "step_000002" in str(info.value) and "no checkpoint verifies" in str(info.value)


@pytest.mark.parametrize("name", ["/etc", "../other", "a/b", "..", "", 3])
def test_latest_json_must_name_a_folder_inside_checkpoints(run, tmp_path, name):
    (tmp_path / "other").mkdir()
    (run / "checkpoints" / "a").mkdir()
    (run / "checkpoints" / "a" / "b").mkdir()
    latest = run / "checkpoints" / "latest.json"
    latest.write_text(json.dumps({"checkpoint": name, "step": 2}))
    with pytest.raises(ckpt.CheckpointError, match=r"latest\.json: 'checkpoint' is .*: expected the name of a folder"):
        _resume(run)
    with pytest.raises(ckpt.CheckpointError, match=r"latest\.json"):
        ckpt.find_checkpoint(run)


def test_latest_json_naming_a_missing_folder_or_bad_json(run):
    latest = run / "checkpoints" / "latest.json"
    latest.write_text(json.dumps({"checkpoint": "step_000099"}))
    with pytest.raises(ckpt.CheckpointNotFoundError, match=r"latest\.json: names checkpoint 'step_000099'"):
        _resume(run)
    latest.write_text("{oops")
    with pytest.raises(ckpt.CheckpointError, match=r"latest\.json: unreadable"):
        _resume(run)


def test_a_damaged_latest_falls_back_to_the_previous_good_checkpoint(pristine, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    names = sorted(p.name for p in (run / "checkpoints").iterdir() if p.is_dir())
    assert names[-2:] == ["step_000001", "step_000002"]
    flip_byte(run / "checkpoints" / "step_000002")
    capsys.readouterr()
    trainer = Trainer(CONFIG, post_and_arm(60), run, quiet=True)
    used = trainer.load_checkpoint(run)
    assert used.name == names[-2] and trainer.step == int(names[-2].split("_")[1])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "step_000002 is damaged" in err[0] and "sha256 mismatch" in err[0] and f"resuming from {used}" in err[0]


def test_no_good_checkpoint_lists_each_and_why(pristine, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(pristine, run)
    folders = sorted(p for p in (run / "checkpoints").iterdir() if p.is_dir())
    for f in folders:
        bad_json(f)
    with pytest.raises(ckpt.CheckpointError, match="no checkpoint verifies") as info:
        _resume(run)
    for f in folders:
        assert f"{f.name}: {f / 'state.json'}: not valid JSON" in str(info.value)
