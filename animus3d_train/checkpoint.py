"""Checkpoints: safetensors for every tensor (field, AdamW state, adapter, RNG states) and JSON for
the rest (step, stage, numpy and Python RNG states, optimizer hyperparameters). Never pickle.

A checkpoint is a folder ``<run>/checkpoints/step_<k>/`` holding ``state.safetensors``,
``state.json`` and the run's ``config.json``; ``<run>/checkpoints/latest.json`` names the newest.

Integrity (format version 2): ``state.json`` records the SHA-256 of ``state.safetensors`` and
``config.json`` (``"files"``) and a SHA-256 of itself (``"digest"``: the digest of its canonical
JSON text, ``sort_keys`` and ``indent=1``, written without the ``"digest"`` key), so every
checkpoint folder can be verified on its own, without a sidecar file. ``latest.json`` must name a
plain folder under ``checkpoints/``. When the newest checkpoint is damaged, resuming falls back to
the newest older one that verifies (:func:`select_checkpoint`). Every failure is a
:class:`CheckpointError`, which the CLI prints as one line.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
import re
import shutil
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from animus3d_io.atomic import staged, write_atomically
from animus3d_io.errors import Animus3DError

STATE_FORMAT = "animus3d.train_state"
STATE_VERSION = 2
READABLE_VERSIONS = (1, 2)  # version 1 predates the digests: read without verifying them
HASHED_FILES = ("state.safetensors", "config.json")
STEP_FOLDER = re.compile(r"step_(\d+)")


class CheckpointError(Animus3DError, ValueError):
    """A checkpoint that cannot be resumed from; the message names the file and what is wrong."""


class CheckpointNotFoundError(CheckpointError, FileNotFoundError):
    """Nothing to resume at the given path."""


def sha256_file(path: Path) -> str:
    """The hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _state_text(body: dict[str, Any]) -> str:
    return json.dumps(body, indent=1, sort_keys=True) + "\n"


def _state_digest(body: dict[str, Any]) -> str:
    rest = {k: v for k, v in body.items() if k != "digest"}
    return hashlib.sha256(_state_text(rest).encode()).hexdigest()


def seal_state(folder: Path, body: dict[str, Any]) -> None:
    """Record the digests of ``folder``'s files in ``body`` and write it as ``state.json``."""
    body = dict(body)
    body["files"] = {name: sha256_file(folder / name) for name in HASHED_FILES}
    body["digest"] = _state_digest(body)
    (folder / "state.json").write_text(_state_text(body))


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


def check_restorable(folder: Path, data: CheckpointData) -> None:
    """Refuse random states that :func:`restore_rng` cannot restore, before anything is restored.

    Each state is set on a fresh generator of its kind (torch, numpy, Python), so this changes nothing;
    a checkpoint without ``"rng"`` in its JSON is left to the caller's own check.

    Raises:
        CheckpointError: a state is missing, of the wrong type or size; the message names the file.
    """
    rng = data.meta.get("rng")
    if not isinstance(rng, dict):
        return
    try:
        torch.Generator().set_state(data.tensors["rng.generator"])
        torch.Generator().set_state(data.tensors["rng.torch"])
        n = rng["numpy"]
        keys = data.tensors["rng.numpy_keys"].numpy().astype(np.uint32)
        np.random.RandomState().set_state((n["kind"], keys, n["pos"], n["has_gauss"], n["cached_gaussian"]))
        p = rng["python"]
        random.Random().setstate((p["version"], tuple(p["state"]), p["gauss_next"]))
    except (KeyError, TypeError, ValueError, OverflowError, IndexError, AttributeError, RuntimeError) as exc:
        raise CheckpointError(
            f"{folder / 'state.json'}: 'rng': the saved random states cannot be restored ({type(exc).__name__}: {exc})"
        ) from None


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


def _fits(value: Any, template: Any) -> bool:
    """Whether a JSON value can stand where the optimizer holds ``template`` (same kind, finite numbers)."""
    if template is None or isinstance(template, bool):
        return value is None or isinstance(value, bool)
    if isinstance(template, (int, float)):
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return False
        try:
            return math.isfinite(float(value))
        except OverflowError:  # an integer of hundreds of digits: no float holds it
            return False
    if isinstance(template, (list, tuple)):
        return (
            isinstance(value, list)
            and len(value) == len(template)
            and all(_fits(v, t) for v, t in zip(value, template))
        )
    return isinstance(value, type(template))


def check_param_groups(state: Path, groups: list[Any], template: list[dict[str, Any]]) -> None:
    """Every saved optimizer group against the optimizer's own, before anything is restored.

    Raises:
        CheckpointError: a group that is not an object, lacks a key, or holds a value of the wrong kind
            (a string for a learning rate, an infinite ε …); the message names the file, the group and the key.
    """
    for index, (group, own) in enumerate(zip(groups, template)):
        if not isinstance(group, dict):
            raise CheckpointError(f"{state}: 'param_groups'[{index}] is {group!r}: expected an object")
        for key, value in own.items():
            if key == "params":
                continue
            if key not in group:
                raise CheckpointError(f"{state}: 'param_groups'[{index}]: missing {key!r}")
            if not _fits(group[key], value):
                shown = repr(group[key])
                shown = shown if len(shown) <= 40 else f"{shown[:10]}…({len(shown)} characters)"
                raise CheckpointError(
                    f"{state}: 'param_groups'[{index}][{key!r}] is {shown}: expected a value like {value!r}"
                )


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
        (tmp / "config.json").write_text(json.dumps(config_json, indent=2, sort_keys=True) + "\n")
        seal_state(tmp, body)
    latest = folder.parent / "latest.json"
    pointer = json.dumps({"checkpoint": folder.name, "step": meta.get("step")}) + "\n"
    write_atomically(latest, lambda tmp: tmp.write_text(pointer))
    return folder


_STEP_FOLDER = re.compile(r"^step_(\d+)$")


def prune_checkpoints(checkpoints: Path, keep: int) -> list[Path]:
    """Delete all but the ``keep`` newest ``step_<k>`` folders in ``checkpoints``; returns those deleted.

    The folder ``latest.json`` names is never deleted, whatever its step, nor anything that is not a
    ``step_<digits>`` folder (temporary folders of a killed save are :mod:`animus3d_io.atomic`'s).
    """
    if keep < 1:
        raise ValueError(f"keep {keep!r}: must be ≥ 1")
    named = None
    latest = checkpoints / "latest.json"
    if latest.is_file():
        try:
            named = _latest_folder(latest).name
        except CheckpointError:
            named = None
    found = []
    for child in checkpoints.iterdir():
        match = _STEP_FOLDER.match(child.name)
        if match and child.is_dir() and not child.is_symlink():
            found.append((int(match.group(1)), child))
    found.sort()
    doomed = [folder for _, folder in found[:-keep] if folder.name != named]
    for folder in doomed:
        shutil.rmtree(folder)
    return doomed


def _latest_folder(latest: Path) -> Path:
    """The checkpoint folder ``latest.json`` names, confined to the folder holding it."""
    try:
        pointer = json.loads(latest.read_text())
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: undecodable, not JSON, a 5000-digit int
        raise CheckpointError(f"{latest}: unreadable: {type(exc).__name__}: {exc}") from None
    if not isinstance(pointer, dict) or "checkpoint" not in pointer:
        raise CheckpointError(f"{latest}: expected an object with a 'checkpoint' name, found {pointer!r}")
    name = pointer["checkpoint"]
    if (
        not isinstance(name, str)
        or name in ("", ".", "..")
        or "/" in name
        or "\\" in name
        or "\0" in name
        or Path(name).is_absolute()
        or Path(name).name != name
    ):
        raise CheckpointError(
            f"{latest}: 'checkpoint' is {name!r}: expected the name of a folder in {latest.parent} "
            "(no path separators, no '..')"
        )
    folder = latest.parent / name
    try:
        inside = folder.is_dir() and folder.resolve().parent == latest.parent.resolve()
    except OSError as exc:  # a name too long for the file system, a loop of links
        shown = name if len(name) <= 80 else f"{name[:40]}…({len(name)} characters)"
        raise CheckpointError(
            f"{latest}: 'checkpoint' is {shown!r}: not a usable folder name ({exc.strerror or exc})"
        ) from None
    if not inside:
        raise CheckpointNotFoundError(f"{latest}: names checkpoint {name!r}, but there is no folder {folder}")
    return folder


def find_checkpoint(path: Path) -> Path:
    """The checkpoint folder for ``--resume PATH``: a checkpoint folder itself, a run folder
    (the checkpoint its ``checkpoints/latest.json`` names) or a ``checkpoints`` folder.

    Raises:
        CheckpointNotFoundError: nothing to resume there; the message says what was looked for.
        CheckpointError: ``latest.json`` is unreadable or names something outside its folder.
    """
    path = Path(path)
    if (path / "state.safetensors").exists():
        return path
    for base in (path / "checkpoints", path):
        latest = base / "latest.json"
        if latest.exists():
            folder = _latest_folder(latest)
            if not (folder / "state.safetensors").exists():
                raise CheckpointNotFoundError(
                    f"{latest}: names checkpoint {folder.name!r}, but {folder}/state.safetensors is missing"
                )
            return folder
    raise CheckpointNotFoundError(f"{path}: no checkpoint here (looked for state.safetensors, checkpoints/latest.json)")


def checkpoint_candidates(path: Path) -> list[Path]:
    """The folders :func:`select_checkpoint` tries, best first: the one ``--resume PATH`` names,
    then (when that came from ``latest.json``) the ``step_<k>`` folders beside it with a lower
    step, newest first."""
    path = Path(path)
    if (path / "state.safetensors").exists():
        return [path]
    for base in (path / "checkpoints", path):
        latest = base / "latest.json"
        if latest.exists():
            first = _latest_folder(latest)
            m = STEP_FOLDER.fullmatch(first.name)
            top = int(m.group(1)) if m else None
            older = []
            for p in base.iterdir():
                mm = STEP_FOLDER.fullmatch(p.name)
                if mm and p.is_dir() and not p.is_symlink() and p != first and (top is None or int(mm.group(1)) < top):
                    older.append((int(mm.group(1)), p))
            return [first] + [p for _, p in sorted(older, reverse=True)]
    return [find_checkpoint(path)]  # raises CheckpointNotFoundError


def select_checkpoint(
    path: Path, check: Callable[[Path, CheckpointData], None] | None = None
) -> tuple[Path, CheckpointData]:
    """Read and verify the checkpoint for ``--resume PATH``, falling back to older ones.

    Args:
        path: what ``--resume`` names (see :func:`find_checkpoint`).
        check: more verification (the trainer's tensor shapes and dtypes); raises
            :class:`CheckpointError`.

    Returns:
        The folder used and its data. When it is not the newest, one line on stderr says which
        checkpoint was damaged, why, and which one is used.

    Raises:
        CheckpointError: no candidate verifies; the message lists each and why.
    """
    failures: list[tuple[Path, str]] = []
    for folder in checkpoint_candidates(path):
        try:
            data = read_checkpoint(folder)
            if check is not None:
                check(folder, data)
            check_restorable(folder, data)
        except CheckpointError as exc:
            failures.append((folder, str(exc)))
            continue
        if failures:
            damaged, why = failures[0]
            print(
                f"animus3d: warning: checkpoint {damaged} is damaged ({why}); resuming from {folder} instead",
                file=sys.stderr,
            )
        return folder, data
    listed = "; ".join(f"{f.name}: {why}" for f, why in failures)
    raise CheckpointError(f"{Path(path)}: no checkpoint verifies ({listed})")


def _verify_files(folder: Path, meta: dict[str, Any]) -> None:
    state = folder / "state.json"
    files = meta.get("files")
    if not isinstance(files, dict) or any(not isinstance(files.get(n), str) for n in HASHED_FILES):
        raise CheckpointError(f"{state}: 'files' must give the sha256 of {list(HASHED_FILES)}, found {files!r}")
    recorded = meta.get("digest")
    actual = _state_digest(meta)
    if recorded != actual:
        raise CheckpointError(f"{state}: sha256 mismatch: recorded {recorded}, found {actual}")
    for name in HASHED_FILES:
        try:
            found = sha256_file(folder / name)
        except OSError as exc:
            raise CheckpointError(f"{folder / name}: unreadable: {exc.strerror or exc}") from None
        if found != files[name]:
            raise CheckpointError(f"{folder / name}: sha256 mismatch: recorded {files[name]}, found {found}")


def read_checkpoint(folder: Path) -> CheckpointData:
    """Read and verify a checkpoint folder written by :func:`write_checkpoint`.

    Raises:
        CheckpointError: a file is missing, unreadable, malformed, or its digest differs.
    """
    folder = Path(folder)
    state = folder / "state.json"
    try:
        meta = json.loads(state.read_text())
    except OSError as exc:
        raise CheckpointError(f"{state}: unreadable: {exc.strerror or exc}") from None
    except (ValueError, RecursionError) as exc:  # undecodable, not JSON, nested too deep, a 5000-digit int
        raise CheckpointError(f"{state}: not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise CheckpointError(f"{state}: expected a JSON object, found {type(meta).__name__}")
    if meta.get("format") != STATE_FORMAT:
        raise CheckpointError(f"{state}: format {meta.get('format')!r}: expected {STATE_FORMAT!r}")
    if meta.get("version") not in READABLE_VERSIONS:
        raise CheckpointError(f"{state}: version {meta.get('version')!r}: this build reads {list(READABLE_VERSIONS)}")
    if meta["version"] >= 2:
        _verify_files(folder, meta)
    try:
        tensors = load_file(str(folder / "state.safetensors"))
    except Exception as exc:  # safetensors raises its own SafetensorError, or OSError
        raise CheckpointError(f"{folder / 'state.safetensors'}: unreadable: {exc}") from None
    return CheckpointData(tensors=tensors, meta=meta)
