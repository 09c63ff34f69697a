"""Trainer checkpoints are written atomically: a write that fails halfway leaves the previous
checkpoint of that name, and ``latest.json``, as they were."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from animus3d_train import checkpoint as ckpt  # noqa: E402


def _write(folder, value: float, step: int):
    return ckpt.write_checkpoint(folder, {"x": torch.full((4,), value)}, {"step": step}, {"config": step})


def test_a_failed_checkpoint_write_keeps_the_old_one(tmp_path, monkeypatch):
    folder = tmp_path / "checkpoints" / "step_000010"
    _write(folder, 1.0, 10)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    latest = (tmp_path / "checkpoints" / "latest.json").read_bytes()

    def half_written(tensors, path, *args, **kwargs):
        with open(path, "wb") as f:
            f.write(b"\x00" * 10)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ckpt, "save_file", half_written)
    with pytest.raises(OSError, match="step_000010: could not save"):
        _write(folder, 2.0, 10)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert (tmp_path / "checkpoints" / "latest.json").read_bytes() == latest
    leftovers = [p.name for p in (tmp_path / "checkpoints").iterdir()]
    assert sorted(leftovers) == ["latest.json", "step_000010"]
    data = ckpt.read_checkpoint(folder)
    assert torch.equal(data.tensors["x"], torch.full((4,), 1.0)) and data.meta["step"] == 10


def test_a_rewritten_checkpoint_replaces_the_old_one_whole(tmp_path):
    folder = tmp_path / "checkpoints" / "step_000010"
    _write(folder, 1.0, 10)
    _write(folder, 3.0, 10)
    data = ckpt.read_checkpoint(folder)
    assert torch.equal(data.tensors["x"], torch.full((4,), 3.0))
    assert json.loads((tmp_path / "checkpoints" / "latest.json").read_text())["checkpoint"] == "step_000010"
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "state.json", "state.safetensors"]
