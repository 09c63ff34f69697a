"""The input kinds the fuzzer knows, and their seeds: small random assets written by our own writers.

The kinds come from the format table, :data:`animus3d_io.registry.FORMATS`, so a format added there is
fuzzed too: :data:`SEED_WRITERS` says how to write a format's seeds (which input kinds it has, e.g. PLY
binary and ASCII, and with which writer options); a format it does not list gets one kind written by
``animus3d_io.save`` to its first suffix. Two readers lie outside the table and have their own kinds:
the motion-field ``.safetensors`` (:func:`animus3d_io.field.load_field`) and the trainer's checkpoint
(``Trainer.load_checkpoint``, the ``animate --resume`` path). A kind whose library is missing, or whose
seeds cannot be written, is skipped, with the reason (:func:`available_kinds`).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import random
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from animus3d_io import SplatAsset
from animus3d_io.errors import MissingDependencyError
from animus3d_io.registry import FORMATS, FormatEntry

from .havoc import Fixup
from .sample import Sample

LOAD_TARGET = "tests.fuzz.targets:load_asset"
FIELD_TARGET = "tests.fuzz.targets:load_motion_field"
CHECKPOINT_TARGET = "tests.fuzz.targets:resume_checkpoint"


@dataclass(frozen=True)
class Variant:
    """One seed of a kind: which asset (a key of :func:`seed_assets`) and the writer's options."""

    asset: str
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class KindSpec:
    """How a format's input kind is written: the file (or folder) name and its seeds."""

    name: str
    filename: str
    variants: tuple[Variant, ...]


@dataclass
class Kind:
    """An input kind the fuzzer feeds to one target.

    Attributes:
        name: e.g. ``"ply-ascii"``; what ``--formats`` selects.
        format: the registry format it belongs to, or None (motion field, checkpoint).
        target: ``"module:function"`` the worker calls with the input's path.
        group: the worker group that runs it (``"io"``; ``"train"`` imports torch).
        make_seeds: writes the seeds under a folder, returns them.
        fixups: run on every mutated input of this kind.
    """

    name: str
    format: str | None
    target: str
    group: str
    make_seeds: Callable[[Path], list[Sample]]
    fixups: tuple[Fixup, ...] = ()


SEED_WRITERS: dict[str, tuple[KindSpec, ...]] = {
    "ply": (
        KindSpec("ply-binary", "seed.ply", (Variant("static"), Variant("sh3"), Variant("moving", {"frame": "asset"}))),
        KindSpec("ply-ascii", "seed.ply", (Variant("static", {"ascii": True}), Variant("sh3", {"ascii": True}))),
    ),
    "ply-sequence": (
        KindSpec("ply-sequence", "seq", (Variant("moving"), Variant("two-frames", {"ascii": True}), Variant("field"))),
    ),
    "usd": (
        KindSpec("usda", "seed.usda", (Variant("moving"), Variant("field"), Variant("static", {"fallback": False}))),
        KindSpec("usdc", "seed.usdc", (Variant("moving"), Variant("field"), Variant("sh3", {"half": True}))),
        KindSpec("usdz", "seed.usdz", (Variant("moving"), Variant("static"))),
    ),
    "gltf": (
        KindSpec(
            "gltf",
            "seed.gltf",
            (
                Variant("moving"),
                Variant("two-frames", {"animation": "morph"}),
                Variant("static", {"buffer": "embedded"}),
            ),
        ),
        KindSpec(
            "glb",
            "seed.glb",
            (
                Variant("moving"),
                Variant("field"),
                Variant("two-frames", {"animation": "morph", "rotation": "short", "opacity": "ubyte"}),
                Variant("sh3"),
            ),
        ),
    ),
}
"""Registry format name -> its input kinds. A format not listed gets :func:`default_spec`."""


def default_spec(entry: FormatEntry) -> KindSpec:
    """One kind for a format :data:`SEED_WRITERS` does not list: our writer, its first suffix, three assets."""
    suffix = next((s for s in entry.suffixes if s), "")
    name = "seed" if entry.directory and not suffix else f"seed{suffix}"
    return KindSpec(entry.name, name, (Variant("moving"), Variant("static"), Variant("field")))


# ------------------------------------------------------------------------------------------ the assets
@lru_cache(maxsize=1)
def seed_assets() -> dict[str, SplatAsset]:
    """The assets every seed is written from: a few dozen splats, 0 to 3 frames, one with a motion field."""
    from tests.strategies import random_asset

    return {
        "moving": random_asset(11, n=24, sh_degree=1, frames=3, extras=True, name="moving"),
        "static": random_asset(12, n=12, sh_degree=0, name="static"),
        "sh3": random_asset(13, n=8, sh_degree=3, name="sh3"),
        "two-frames": random_asset(14, n=32, sh_degree=2, frames=2, name="two"),
        "field": field_asset(),
    }


def field_asset(seed: int = 15) -> SplatAsset:
    """16 splats moved by a tiny motion field (3 frames at 4 fps, a 3³×2 grid, 4-wide MLPs), in RUB."""
    from animus3d_io.field import FieldDrivenMotion, MotionField, MotionFieldConfig
    from animus3d_io.field.config import GridConfig, MLPConfig
    from tests.strategies import random_asset

    config = MotionFieldConfig(
        bounds_min=(-3, -3, -3),
        bounds_max=(3, 3, 3),
        frames=3,
        grid=GridConfig(resolution=(3, 3, 3, 2), multires=(1,), features=2),
        mlp=MLPConfig(trunk_width=4, head_width=4),
    )
    asset = random_asset(seed, n=16, sh_degree=0, name="field")
    return asset.replace(
        motion=FieldDrivenMotion(MotionField.initial(config, seed=seed)),
        metadata=asset.metadata.replace(frame="RUB", fps=4.0),
    )


# ------------------------------------------------------------------------------------------ the writers
def _registry_seeds(entry: FormatEntry, spec: KindSpec, root: Path) -> list[Sample]:
    import animus3d_io

    out = []
    for i, variant in enumerate(spec.variants):
        folder = root / f"{i}"
        folder.mkdir(parents=True)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "a single PLY holds only the canonical splats" and the like
            try:
                animus3d_io.save(
                    seed_assets()[variant.asset], folder / spec.filename, format=entry.name, **variant.options
                )
            except (ValueError, TypeError, NotImplementedError) as exc:  # this writer cannot hold that asset
                if entry.name in SEED_WRITERS:
                    raise
                warnings.warn(f"fuzz seeds: {entry.name}: {variant.asset}: {exc}", stacklevel=1)
                continue
        out.append(Sample.read_from(folder, spec.filename))
    return out


def _field_seeds(root: Path) -> list[Sample]:
    from animus3d_io.field import save_field

    out = []
    for i, sidecar in enumerate((True, False)):
        folder = root / f"{i}"
        folder.mkdir(parents=True)
        save_field(seed_assets()["field"].motion.field, folder / "seed.safetensors")
        if not sidecar:
            (folder / "seed.json").unlink()
        out.append(Sample.read_from(folder, "seed.safetensors"))
    return out


def checkpoint_scene() -> tuple[Any, SplatAsset]:
    """``(RunConfig, asset)`` of the checkpoint seeds, and of the trainer that resumes them."""
    from tests._trainer_scenes import post_and_arm, tiny_config

    return tiny_config(iters=4, checkpoint_every=1, adapter_iters=0), post_and_arm(60)


def _checkpoint_seeds(root: Path) -> list[Sample]:
    from animus3d_train.trainer import Trainer

    config, asset = checkpoint_scene()
    run = root / "run"
    Trainer(config, asset, run, quiet=True).run(stop_after=2)
    files = {
        p.relative_to(root).as_posix(): p.read_bytes() for p in sorted((run / "checkpoints").rglob("*")) if p.is_file()
    }
    return [Sample(files, "run")]


def reseal_checkpoints(rng: random.Random, sample: Sample) -> None:
    """Most of the time, record the mutated files' digests in each ``state.json`` as the trainer would, so
    the checks after the digests (tensor dtypes and shapes, the JSON fields) are reached."""
    if rng.random() < 0.25:
        return
    from animus3d_train.checkpoint import HASHED_FILES, _state_digest, _state_text

    for name in [n for n in sample.files if n.endswith("/state.json")]:
        folder = name[: -len("state.json")]
        try:
            body = json.loads(sample.files[name])
        except (ValueError, RecursionError):
            continue
        if not isinstance(body, dict):
            continue
        body["files"] = {
            f: hashlib.sha256(sample.files[folder + f]).hexdigest() for f in HASHED_FILES if folder + f in sample.files
        }
        body["digest"] = _state_digest(body)
        sample.files[name] = _state_text(body).encode()
    sample.notes.append("resealed")


# ---------------------------------------------------------------------------------------------- kinds
def _module_ok(*names: str) -> str | None:
    """None when every module imports, else why not."""
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            return f"needs {name} ({exc})"
    return None


def all_kinds() -> tuple[list[Kind], dict[str, str]]:
    """``(kinds, skipped)``: every kind that can run here, and ``{name: reason}`` for those that cannot."""
    kinds: list[Kind] = []
    skipped: dict[str, str] = {}
    for entry in FORMATS:
        specs = SEED_WRITERS.get(entry.name) or (default_spec(entry),)
        try:
            module = entry.load_module()
        except MissingDependencyError as exc:
            for spec in specs:
                skipped[spec.name] = str(exc)
            continue
        if not callable(getattr(module, "write", None)):
            for spec in specs:
                skipped[spec.name] = f"format {entry.name!r} has no writer to make seeds with"
            continue
        for spec in specs:
            kinds.append(
                Kind(
                    spec.name, entry.name, LOAD_TARGET, "io", lambda root, e=entry, s=spec: _registry_seeds(e, s, root)
                )
            )
    why = _module_ok("safetensors")
    if why is None:
        kinds.append(Kind("motion-field", None, FIELD_TARGET, "io", _field_seeds))
    else:
        skipped["motion-field"] = why
    why = _module_ok("torch", "animus3d_train.trainer")
    if why is None:
        kinds.append(Kind("checkpoint", None, CHECKPOINT_TARGET, "train", _checkpoint_seeds, (reseal_checkpoints,)))
    else:
        skipped["checkpoint"] = why
    return kinds, skipped


def select(kinds: Sequence[Kind], wanted: Sequence[str] | None) -> list[Kind]:
    """The kinds named in ``wanted`` (a kind's name or its registry format's, e.g. ``usd``); all when None.

    Raises:
        ValueError: a name that matches no kind.
    """
    if not wanted:
        return list(kinds)
    chosen = []
    for name in wanted:
        hits = [k for k in kinds if name in (k.name, k.format)]
        if not hits:
            raise ValueError(f"no fuzz kind {name!r} here; available: {', '.join(k.name for k in kinds)}")
        chosen += [k for k in hits if k not in chosen]
    return chosen


def write_seeds(kinds: Sequence[Kind], root: Path | None = None) -> tuple[dict[str, list[Sample]], dict[str, str]]:
    """``(seeds, skipped)``: every kind's seeds, written under ``root`` (a temporary folder when None), and
    ``{name: reason}`` for a kind none of whose seeds could be written (a format our writers cannot fill)."""
    base = Path(tempfile.mkdtemp(prefix="animus3d-fuzz-seeds-")) if root is None else root
    out, skipped = {}, {}
    for kind in kinds:
        folder = base / kind.name
        folder.mkdir(parents=True, exist_ok=True)
        seeds = kind.make_seeds(folder)
        if seeds:
            out[kind.name] = seeds
        else:
            skipped[kind.name] = "no seed could be written (see the warnings)"
    return out, skipped
