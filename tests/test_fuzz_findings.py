"""What the fuzzer (``tests/fuzz``, ``bench/fuzz.py``) found, each as its smallest reproducer and the located
error it must now give. Every case raised a raw exception (or handed back an invalid asset) before its fix.

The checkpoint cases edit a checkpoint the trainer wrote and re-seal its digests, as the fuzzer does, so the
damage gets past the SHA-256 check to the reads behind it (a checkpoint damaged without re-sealing is refused
by the digest, see tests/test_checkpoint_integrity.py).
"""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

import animus3d_io
from animus3d_io.errors import FormatError
from tests.strategies import random_asset


# ------------------------------------------------------------------------------------------------ readers
def _usda_non_utf8_word(tmp: Path) -> Path:
    """USD's parser quotes the bad line; ``str()`` of its exception then raised UnicodeDecodeError."""
    path = tmp / "h.usda"
    animus3d_io.save(random_asset(2, n=6, sh_degree=0), path)
    path.write_bytes(path.read_bytes().replace(b"def ", b"d\x80ef ", 1))
    return path


def _usda_non_utf8_string(tmp: Path) -> Path:
    path = tmp / "h.usda"
    animus3d_io.save(random_asset(2, n=6, sh_degree=0), path)
    path.write_bytes(path.read_bytes().replace(b'defaultPrim = "', b'defaultPrim = "\x80', 1))
    return path


def _gltf_morph_frame_times_backwards(tmp: Path) -> Path:
    """A morph animation's frameTimes were taken without checking their order: an invalid asset came back."""
    path = tmp / "h.gltf"
    animus3d_io.save(random_asset(14, n=8, sh_degree=0, frames=2), path, animation="morph")
    doc = json.loads(path.read_text())
    doc["extensions"]["ANIMUS3D_splat_asset"]["animation"]["frameTimes"][0] = 10**12
    path.write_text(json.dumps(doc))
    return path


def _gltf_buffer_name_too_long(tmp: Path) -> Path:
    """``Path.is_file()`` raised OSError (File name too long) for a 300-character buffer uri."""
    path = tmp / "h.gltf"
    animus3d_io.save(random_asset(2, n=6, sh_degree=0), path)
    doc = json.loads(path.read_text())
    doc["buffers"][0]["uri"] = "a" * 300
    path.write_text(json.dumps(doc))
    return path


def _gltf_foreign_color_space_a_number(tmp: Path) -> Path:
    """Found by the 30-minute run: another tool's glTF (no vendor extension) with ``colorSpace: 0`` was read
    into an asset that failed validation."""
    path = tmp / "h.gltf"
    animus3d_io.save(random_asset(3, n=6, sh_degree=0), path)
    doc = json.loads(path.read_text())
    del doc["extensions"]["ANIMUS3D_splat_asset"]
    doc["extensionsUsed"] = [e for e in doc["extensionsUsed"] if e != "ANIMUS3D_splat_asset"]
    doc["meshes"][0]["primitives"][0]["extensions"]["KHR_gaussian_splatting"]["colorSpace"] = 0
    path.write_text(json.dumps(doc))
    return path


def _usd_sh_of_another_type(tmp: Path) -> Path:
    """The SH attribute of another type than the schema's: the error named no file (its attribute had no path)."""
    pytest.importorskip("pxr")
    from tests.test_hostile_inputs import edited_usd, retyped

    return edited_usd(tmp, retyped("radiance:sphericalHarmonicsCoefficients", "float[]", [0.5] * 18))


READER_CASES = [
    (
        "gltf-foreign-color-space-a-number",
        _gltf_foreign_color_space_a_number,
        r"h\.gltf: element 'meshes\[0\]\.primitives\.extensions\.KHR_gaussian_splatting': property 'colorSpace': "
        r"value 0: colorSpace must be one of",
    ),
    (
        "usda-non-utf8-byte-in-a-word",
        _usda_non_utf8_word,
        r"h\.usda: USD cannot open the file: line \d+: byte 0x80 at offset \d+ is not UTF-8; "
        r"a usda layer is UTF-8 text",
    ),
    (
        "usda-non-utf8-byte-in-a-string",
        _usda_non_utf8_string,
        r"h\.usda: USD cannot open the file: line 9: byte 0x80 at offset \d+ is not UTF-8",
    ),
    (
        "gltf-morph-frame-times-backwards",
        _gltf_morph_frame_times_backwards,
        r"h\.gltf: element 'extensions\.ANIMUS3D_splat_asset\.animation': row 1: property 'frameTimes': value "
        r"0\.04\d*: frameTimes must be strictly increasing",
    ),
    (
        "usd-sh-coefficients-of-another-type",
        _usd_sh_of_another_type,
        r"h\.usda: element '/random/Splats': property 'radiance:sphericalHarmonicsCoefficients': holds a FloatArray, "
        r"not the float3\[\] the schema defines",
    ),
    (
        "gltf-buffer-uri-too-long",
        _gltf_buffer_name_too_long,
        r"h\.gltf: element 'buffers\[0\]': property 'uri': value 'a{20,}\.\.\.: the buffer file cannot be read "
        r"\(File name too long\)",
    ),
]


@pytest.mark.parametrize(("case", "build", "match"), READER_CASES, ids=[c[0] for c in READER_CASES])
def test_fuzz_findings_in_the_readers_are_located_errors(
    tmp_path: Path, case: str, build: Callable, match: str
) -> None:
    path = build(tmp_path)
    with pytest.raises(FormatError) as caught:
        animus3d_io.load(path)
    assert re.search(match, str(caught.value)), str(caught.value)


def test_usd_text_of_an_undecodable_message_is_readable() -> None:
    pytest.importorskip("pxr")
    from animus3d_io.formats.usd.usdz import UNDECODABLE, tf_text

    class Diagnostic:
        @property
        def commentary(self) -> str:
            raise UnicodeDecodeError("utf-8", b"\x80", 0, 1, "invalid start byte")

    class Undecodable(RuntimeError):
        def __str__(self) -> str:
            raise UnicodeDecodeError("utf-8", b"\x80", 0, 1, "invalid start byte")

    assert tf_text(Undecodable(Diagnostic(), "Failed to open layer")) == f"{UNDECODABLE}\nFailed to open layer"
    assert tf_text(RuntimeError("plain")) == "plain"


# -------------------------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def pristine_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("torch")
    from animus3d_train.trainer import Trainer
    from tests.fuzz.seeds import checkpoint_scene

    config, asset = checkpoint_scene()
    run = tmp_path_factory.mktemp("fuzz-findings") / "run"
    Trainer(config, asset, run, quiet=True).run(stop_after=1)
    return run


@pytest.fixture
def run(pristine_run: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(pristine_run, dst)
    return dst


def _resume(run: Path) -> Path:
    from animus3d_train.trainer import Trainer
    from tests.fuzz.seeds import checkpoint_scene

    config, asset = checkpoint_scene()
    return Trainer(config, asset, run.parent / "resumer", quiet=True).load_checkpoint(run)


def _edit_json(path: Path, edit: Callable[[dict], None], reseal: bool = True) -> None:
    from animus3d_train import checkpoint as ckpt

    body = json.loads(path.read_text())
    edit(body)
    path.write_text(json.dumps(body))
    if reseal:
        state = path.parent / "state.json"
        ckpt.seal_state(path.parent, json.loads(state.read_text()))


def _step(run: Path) -> Path:
    return run / "checkpoints" / "step_000001"


def _python_rng_short(run: Path) -> None:
    _edit_json(_step(run) / "state.json", lambda b: b["rng"]["python"]["state"].pop(202))


def _python_rng_negative(run: Path) -> None:
    _edit_json(_step(run) / "state.json", lambda b: b["rng"]["python"]["state"].__setitem__(361, -(2**63) - 1))


def _python_rng_not_ints(run: Path) -> None:
    _edit_json(_step(run) / "state.json", lambda b: b["rng"]["python"]["state"].__setitem__(613, [[]]))


def _config_differs(run: Path) -> None:
    _edit_json(_step(run) / "config.json", lambda b: b["field"]["mlp"].update(trunk_width=8))


def _config_huge_number(run: Path) -> None:
    _edit_json(_step(run) / "config.json", lambda b: b["camera"]["azimuth_range"].__setitem__(0, 10**400))


def _config_deep(run: Path) -> None:
    path = _step(run) / "config.json"
    text = path.read_text()
    assert '"field": {' in text
    path.write_text(text.replace('"field": {', '"field": {"deep": ' + "[" * 100_000 + "]" * 100_000 + ", ", 1))
    from animus3d_train import checkpoint as ckpt

    ckpt.seal_state(path.parent, json.loads((path.parent / "state.json").read_text()))


def _state_deep(run: Path) -> None:
    (_step(run) / "state.json").write_text("[" * 100_000 + "]" * 100_000)


def _latest_deep(run: Path) -> None:
    (run / "checkpoints" / "latest.json").write_text('{"checkpoint": ' + "[" * 100_000 + "]" * 100_000 + "}")


def _latest_long_name(run: Path) -> None:
    (run / "checkpoints" / "latest.json").write_text(json.dumps({"checkpoint": "a" * 300}))


def _param_group_not_an_object(run: Path) -> None:  # found by the 30-minute run (seed 0, input 2524)
    _edit_json(_step(run) / "state.json", lambda b: b["param_groups"].__setitem__(0, -(2**63) - 1))


def _param_group_lr_a_string(run: Path) -> None:
    _edit_json(_step(run) / "state.json", lambda b: b["param_groups"][1].update(lr="fast"))


def _param_group_lr_a_huge_integer(run: Path) -> None:  # found by the 30-minute run (seed 0, input 14304)
    _edit_json(_step(run) / "state.json", lambda b: b["param_groups"][0].update(lr=10**400))


CHECKPOINT_CASES = [
    (
        "param-group-lr-a-huge-integer",
        _param_group_lr_a_huge_integer,
        r"step_000001/state\.json: 'param_groups'\[0\]\['lr'\] is 1000000000…\(401 characters\): expected a value like",
    ),
    (
        "param-group-not-an-object",
        _param_group_not_an_object,
        r"step_000001/state\.json: 'param_groups'\[0\] is -9223372036854775809: expected an object",
    ),
    (
        "param-group-lr-a-string",
        _param_group_lr_a_string,
        r"step_000001/state\.json: 'param_groups'\[1\]\['lr'\] is 'fast': expected a value like 0\.001",
    ),
    (
        "python-rng-state-short",
        _python_rng_short,
        r"step_000001/state\.json: 'rng': the saved random states cannot be restored \(ValueError: state vector is "
        r"the wrong size\)",
    ),
    (
        "python-rng-state-negative",
        _python_rng_negative,
        r"state\.json: 'rng': the saved random states cannot be restored \(OverflowError: ",
    ),
    (
        "python-rng-state-not-ints",
        _python_rng_not_ints,
        r"state\.json: 'rng': the saved random states cannot be restored \(TypeError: ",
    ),
    ("config-differs", _config_differs, r"step_000001: the checkpoint's config differs from this run's in \['field'\]"),
    (
        "config-huge-number",
        _config_huge_number,
        r"step_000001/config\.json: unreadable: OverflowError: int too large to convert to float",
    ),
    ("config-deep", _config_deep, r"step_000001/config\.json: unreadable: RecursionError"),
    ("state-deep", _state_deep, r"step_000001/state\.json: not valid JSON: maximum recursion depth"),
    ("latest-deep", _latest_deep, r"checkpoints/latest\.json: unreadable: RecursionError"),
    (
        "latest-long-name",
        _latest_long_name,
        r"latest\.json: 'checkpoint' is 'a{40}…\(300 characters\)': not a usable folder name \(File name too long\)",
    ),
]


@pytest.mark.parametrize(("case", "damage", "match"), CHECKPOINT_CASES, ids=[c[0] for c in CHECKPOINT_CASES])
def test_fuzz_findings_in_the_checkpoint_reader_are_checkpoint_errors(
    run: Path, case: str, damage: Callable, match: str
) -> None:
    from animus3d_train.checkpoint import CheckpointError

    damage(run)
    with pytest.raises(CheckpointError) as caught:
        _resume(run)
    assert isinstance(caught.value, ValueError)  # what the config check raised before
    assert re.search(match, str(caught.value)), str(caught.value)


def test_a_run_config_that_is_not_one_is_a_value_error_naming_the_file(tmp_path: Path) -> None:
    """``animate --resume`` reads the checkpoint's config.json first, and prints a ValueError as one line."""
    pytest.importorskip("torch")
    from animus3d_train.config import RunConfig
    from tests.fuzz.seeds import checkpoint_scene

    body = checkpoint_scene()[0].to_json()
    body["camera"]["azimuth_range"] = [10**400, 0]
    path = tmp_path / "config.json"
    path.write_text(json.dumps(body))
    with pytest.raises(ValueError, match=r"config\.json: not a run config: OverflowError: int too large"):
        RunConfig.load(path)
    path.write_text('{"train": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(ValueError, match=r"config\.json: not a run config: RecursionError"):
        RunConfig.load(path)
