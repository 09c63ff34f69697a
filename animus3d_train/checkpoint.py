"""Checkpoints: safetensors for every tensor (field, AdamW state, adapter, RNG states) and JSON for
the rest (step, stage, numpy and Python RNG states, optimizer hyperparameters). Never pickle.

A checkpoint is a folder ``<run>/checkpoints/step_<k>/`` holding ``state.safetensors``,
``state.json`` and the run's ``config.json``; ``<run>/checkpoints/latest.json`` names the newest.
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from animus3d_io.atomic import staged, write_atomically

STATE_FORMAT = "animus3d.train_state"
STATE_VERSION = 1


@dataclass
class CheckpointData:
    """What a checkpoint restores.

    Attributes:
        tensors: name -> tensor (``field.*``, ``optim.*``, ``adapter.*``, ``rng.*``).
        meta: the JSON part (``step``, ``stage``, RNG states, ``param_groups``, ``extra``).
    """

    tensors: dict[str, torch.Tensor]
    meta: dict[str, Any]


def capture_rng(generator: torch.Generator) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The run generator's, torch's, numpy's and Python's RNG states (tensors, JSON)."""
    np_state = np.random.get_state()
    tensors = {
        "rng.generator": generator.get_state(),
        "rng.torch": torch.get_rng_state(),
        "rng.numpy_keys": torch.from_numpy(np.asarray(np_state[1], dtype=np.int64)),
    }
    py = random.getstate()
    meta = {
        "numpy": {
            "kind": np_state[0],
            "pos": int(np_state[2]),
            "has_gauss": int(np_state[3]),
            "cached_gaussian": float(np_state[4]),
        },
        "python": {"version": py[0], "state": list(py[1]), "gauss_next": py[2]},
    }
    return tensors, meta


def restore_rng(generator: torch.Generator, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    """Inverse of :func:`capture_rng`."""
    generator.set_state(tensors["rng.generator"])
    torch.set_rng_state(tensors["rng.torch"])
    n = meta["numpy"]
    keys = tensors["rng.numpy_keys"].numpy().astype(np.uint32)
    np.random.set_state((n["kind"], keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))
    p = meta["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss_next"]))


def optimizer_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list[dict[str, Any]]]:
    """AdamW state as ``optim.<param index>.<key>`` tensors plus the JSON param groups."""
    sd = optimizer.state_dict()
    tensors = {}
    for index, state in sd["state"].items():
        for key, value in state.items():
            t = (value if isinstance(value, torch.Tensor) else torch.tensor(value)).detach().cpu().clone()
            tensors[f"optim.{index}.{key}"] = t.reshape(1) if t.ndim == 0 else t
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in sd["param_groups"]]
    return tensors, groups


def load_optimizer(
    optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], groups: list[dict[str, Any]]
) -> None:
    """Restore what :func:`optimizer_tensors` captured (scalar ``step`` tensors keep their shape)."""
    template = optimizer.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in tensors.items():
        if not name.startswith("optim."):
            continue
        _, index, key = name.split(".", 2)
        v = value.reshape(()) if key == "step" else value
        state.setdefault(int(index), {})[key] = v
    fixed = []
    for g, t in zip(groups, template["param_groups"]):
        g = dict(g)
        g["params"] = t["params"]
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        fixed.append(g)
    if len(groups) != len(template["param_groups"]):
        raise ValueError(
            f"checkpoint: {len(groups)} optimizer groups, the optimizer has {len(template['param_groups'])}"
        )
    optimizer.load_state_dict({"state": state, "param_groups": fixed})


def write_checkpoint(
    folder: Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any], config_json: dict[str, Any]
) -> Path:
    """Write a checkpoint folder atomically, then point ``latest.json`` at it.

    The files go into a temporary folder beside ``folder`` (named so that a later save can
    recognise and remove it if this process is killed), are flushed to the disk, and the folder is
    renamed onto ``folder`` (:func:`animus3d_io.atomic.staged`): a failed or killed write leaves
    the previous checkpoint of that name, and ``latest.json``, as they were.
    """
    folder = Path(folder)
    body = {"format": STATE_FORMAT, "version": STATE_VERSION, **meta}
    with staged(folder) as stage:
        tmp = stage.reserve(folder, directory=True)
        save_file({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, str(tmp / "state.safetensors"))
        (tmp / "state.json").write_text(json.dumps(body, indent=1, sort_keys=True) + "\n")
        (tmp / "config.json").write_text(json.dumps(config_json, indent=2, sort_keys=True) + "\n")
    latest = folder.parent / "latest.json"
    pointer = json.dumps({"checkpoint": folder.name, "step": meta.get("step")}) + "\n"
    write_atomically(latest, lambda tmp: tmp.write_text(pointer))
    return folder


def find_checkpoint(path: Path) -> Path:
    """The checkpoint folder for ``--resume PATH``: a checkpoint folder itself, a run folder
    (its newest checkpoint) or a ``checkpoints`` folder.

    Raises:
        FileNotFoundError: nothing to resume there; the message says what was looked for.
    """
    path = Path(path)
    if (path / "state.safetensors").exists():
        return path
    for base in (path / "checkpoints", path):
        latest = base / "latest.json"
        if latest.exists():
            name = json.loads(latest.read_text())["checkpoint"]
            folder = base / name
            if (folder / "state.safetensors").exists():
                return folder
            raise FileNotFoundError(f"{latest}: names checkpoint {name!r}, but {folder}/state.safetensors is missing")
    raise FileNotFoundError(f"{path}: no checkpoint here (looked for state.safetensors, checkpoints/latest.json)")


def read_checkpoint(folder: Path) -> CheckpointData:
    """Read a checkpoint folder written by :func:`write_checkpoint`."""
    folder = Path(folder)
    tensors = load_file(str(folder / "state.safetensors"))
    meta = json.loads((folder / "state.json").read_text())
    if meta.get("format") != STATE_FORMAT:
        raise ValueError(f"{folder / 'state.json'}: format {meta.get('format')!r}: expected {STATE_FORMAT!r}")
    if meta.get("version") != STATE_VERSION:
        raise ValueError(f"{folder / 'state.json'}: version {meta.get('version')!r}: this build reads {STATE_VERSION}")
    return CheckpointData(tensors=tensors, meta=meta)
