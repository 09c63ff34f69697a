"""Standalone storage of a motion field (.safetensors + .json), the ``bake`` command, and
(where the USD / glTF writers already embed fields) the round trip through ``animus3d_io.load``
in a Python that cannot import torch."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import textwrap
from argparse import Namespace
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import animus3d_io
from animus3d_io import Metadata, SplatAsset
from animus3d_io.errors import FormatError
from animus3d_io.field import (
    FieldDrivenMotion,
    GridConfig,
    MLPConfig,
    MotionField,
    MotionFieldConfig,
    field_view,
    load_field,
    save_field,
)
from animus3d_io.field.storage import METADATA_KEY, field_from_bytes, field_to_bytes

from .strategies import random_splats
from .test_motion_field import IN_TINY_BOUNDS, random_field, tiny_config

SCHEMA = json.loads((Path(animus3d_io.__file__).parent / "schemas" / "motion_field_config.schema.json").read_text())
REPO = Path(__file__).resolve().parents[1]


def _bits_equal(a: MotionField, b: MotionField) -> bool:
    return (
        a.config == b.config
        and a.arrays.keys() == b.arrays.keys()
        and all(
            a.arrays[k].dtype == b.arrays[k].dtype and a.arrays[k].tobytes() == b.arrays[k].tobytes() for k in a.arrays
        )
    )


small_configs = st.builds(
    lambda res, mult, f, hd, heads: MotionFieldConfig(
        grid=GridConfig(resolution=res, multires=mult, features=f),
        mlp=MLPConfig(trunk_width=5, trunk_depth=1, head_width=4, head_depth=hd),
        heads=("dpos",) + heads,
    ),
    st.tuples(*[st.integers(2, 6)] * 4),
    st.lists(st.integers(1, 2), min_size=1, max_size=2).map(tuple),
    st.integers(1, 4),
    st.integers(1, 3),
    st.sampled_from([(), ("drot",), ("drot", "dscale", "dopacity")]),
)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cfg=small_configs, seed=st.integers(0, 2**31 - 1))
def test_safetensors_round_trip_is_bit_exact(tmp_path, cfg, seed):
    rng = np.random.default_rng(seed)
    arrays = {k: rng.standard_normal(s).astype(np.float32) for k, s in cfg.array_shapes().items()}
    arrays[next(iter(arrays))].flat[0] = np.float32(-0.0)  # signed zero and subnormals survive
    arrays[next(iter(arrays))].flat[-1] = np.float32(1e-42)
    field = MotionField(cfg, arrays)
    path = tmp_path / f"field{seed}.safetensors"
    written = save_field(field, path)
    assert written == [path, path.with_suffix(".json")]
    back = load_field(path)
    assert _bits_equal(field, back)
    assert _bits_equal(field, field_from_bytes(field_to_bytes(field)))


def test_files_are_what_the_docs_say(tmp_path):
    import safetensors.numpy
    from safetensors import safe_open

    field = random_field(tiny_config(), seed=1)
    path = tmp_path / "walk_field.safetensors"
    save_field(field, path)
    sidecar = json.loads(path.with_suffix(".json").read_text())
    jsonschema.validate(sidecar, SCHEMA)  # an independent check of the sidecar
    with safe_open(str(path), framework="np") as f:
        meta = f.metadata()
        keys = set(f.keys())
    assert json.loads(meta[METADATA_KEY]) == sidecar == field.config.to_json()
    assert keys == set(field.config.array_shapes())
    raw = safetensors.numpy.load_file(str(path))
    assert all(raw[k].dtype == np.float32 and raw[k].tobytes() == field.arrays[k].tobytes() for k in raw)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk_field.json", "walk_field.safetensors"]


def _write_raw(path: Path, arrays: dict, metadata: dict | None) -> None:
    import safetensors.numpy

    safetensors.numpy.save_file(arrays, str(path), metadata=metadata)


def _case_truncated(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[:5])


def _case_header_too_long(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[:8] = struct.pack("<Q", len(data) * 10)
    p.write_bytes(bytes(data))


def _case_body_truncated(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[:-16])


def _case_sidecar_differs(p: Path) -> None:
    side = p.with_suffix(".json")
    data = json.loads(side.read_text())
    data["time"]["range"] = [0.0, 9.0]
    side.write_text(json.dumps(data))


def _case_sidecar_schema(p: Path) -> None:
    side = p.with_suffix(".json")
    data = json.loads(side.read_text())
    data["grid"]["features"] = "32"
    side.write_text(json.dumps(data))


def _case_sidecar_not_json(p: Path) -> None:
    p.with_suffix(".json").write_text("{not json")


def _case_no_config(p: Path) -> None:
    field = load_field(p)
    p.with_suffix(".json").unlink()
    _write_raw(p, dict(field.arrays), None)


def _case_wrong_shape(p: Path) -> None:
    field = load_field(p)
    arrays = dict(field.arrays)
    arrays["mlp.trunk.0.weight"] = np.zeros((8, 5), np.float32)
    _write_raw(p, arrays, {METADATA_KEY: json.dumps(field.config.to_json())})


def _case_float16(p: Path) -> None:
    field = load_field(p)
    arrays = dict(field.arrays)
    arrays["level0.plane_xt"] = arrays["level0.plane_xt"].astype(np.float16)
    _write_raw(p, arrays, {METADATA_KEY: json.dumps(field.config.to_json())})


def _case_nan(p: Path) -> None:
    field = load_field(p)
    arrays = {k: v.copy() for k, v in field.arrays.items()}
    arrays["head.drot.1.bias"][2] = np.inf
    _write_raw(p, arrays, {METADATA_KEY: json.dumps(field.config.to_json())})


def _case_bad_metadata_json(p: Path) -> None:
    field = load_field(p)
    p.with_suffix(".json").unlink()
    _write_raw(p, dict(field.arrays), {METADATA_KEY: "{oops"})


@pytest.mark.parametrize(
    "corrupt,match",
    [
        (_case_truncated, r"field.safetensors: value 5: too short for a safetensors header"),
        (
            _case_header_too_long,
            r"field.safetensors: property 'header length': value \d+: safetensors header length exceeds",
        ),
        (_case_body_truncated, r"field.safetensors: not a readable safetensors blob"),
        (_case_sidecar_differs, r"field.json: config differs from the one in field.safetensors's metadata"),
        (
            _case_sidecar_schema,
            r"field.json: property 'config': motion field config does not match .*grid/features: "
            r"value '32'",
        ),
        (_case_sidecar_not_json, r"field.json: property 'config': motion field config is not valid JSON"),
        (_case_no_config, r"field.safetensors: safetensors metadata has no 'animus3d.motion_field.config'"),
        (
            _case_wrong_shape,
            r"field.safetensors: property 'mlp.trunk.0.weight': value \[8, 5\]: shape must be \[8, 6\]",
        ),
        (_case_float16, r"field.safetensors: property 'level0.plane_xt': value 'float16': motion field arrays must be"),
        (_case_nan, r"field.safetensors: property 'head.drot.1.bias': value inf: not finite at index \[2\]"),
        (
            _case_bad_metadata_json,
            r"field.safetensors: property \"metadata 'animus3d.motion_field.config'\": "
            r"motion field config is not valid JSON",
        ),
    ],
)
def test_malformed_field_files_are_refused_with_located_messages(tmp_path, corrupt, match):
    path = tmp_path / "field.safetensors"
    save_field(random_field(tiny_config(), seed=2), path)
    corrupt(path)
    with pytest.raises(FormatError, match=match):
        load_field(path)


def test_a_failed_save_leaves_nothing_behind(tmp_path):
    field = random_field(tiny_config(), seed=3)
    with pytest.raises(ValueError, match=r"must end in .safetensors"):
        save_field(field, tmp_path / "field.bin")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(FileNotFoundError, match="no such file"):
        load_field(tmp_path / "missing.safetensors")


# ---------------------------------------------------------------------------------- the bake command
def _field_asset(n=10) -> SplatAsset:
    field = random_field(tiny_config(), seed=4, scale=0.2)
    return SplatAsset(random_splats(0, n, **IN_TINY_BOUNDS), FieldDrivenMotion(field), Metadata(name="walk", fps=8.0))


def test_bake_command_rebakes_at_the_requested_rate(tmp_path, capsys):
    """Real files in and out: the command reads as info/validate/convert do (USD in a child process)."""
    from animus3d_io.cli import bake as bake_cmd

    source = tmp_path / "in.glb"
    animus3d_io.save(_field_asset(), source)
    out = tmp_path / "out.glb"
    assert bake_cmd.run(Namespace(input=source, output=out, fps=30.0, frames=None, format=None, input_format=None)) == 0
    assert "baked 61 frames" in capsys.readouterr().out
    back = animus3d_io.load(out)
    view = field_view(back.motion)
    assert view is not None and view.motion.baked.num_frames == 61 and back.metadata.fps == 30.0
    assert view.cache_problems(back.splats) == []
    assert bake_cmd.run(Namespace(input=source, output=out, fps=None, frames=31, format=None, input_format=None)) == 0
    back = animus3d_io.load(out)
    assert field_view(back.motion).motion.baked.num_frames == 31 and back.metadata.fps == 15.0


def test_bake_command_refuses_an_asset_without_a_field(tmp_path, capsys):
    from animus3d_io.cli import bake as bake_cmd

    source = tmp_path / "in.ply"
    animus3d_io.save(_field_asset().replace(motion=None), source)
    assert (
        bake_cmd.run(
            Namespace(input=source, output=tmp_path / "o.ply", fps=30.0, frames=None, format=None, input_format=None)
        )
        == 1
    )
    assert "in.ply: holds no motion field (its motion is static)" in capsys.readouterr().err
    assert not (tmp_path / "o.ply").exists()


# ---------------------------------------------------------------------------------- through USD / glTF
NO_TORCH = textwrap.dedent("""
    import sys
    sys.modules["torch"] = None  # any import of torch now fails
    import json, numpy as np, animus3d_io
    from animus3d_io.field import FieldDrivenMotion, bake
    from animus3d_io.transforms import TransformedMotion
    asset = animus3d_io.load(sys.argv[1])
    inner = asset.motion.inner if isinstance(asset.motion, TransformedMotion) else asset.motion
    assert isinstance(inner, FieldDrivenMotion), type(asset.motion)
    times = inner.field.config.frame_times(int(sys.argv[2]))
    baked = asset.motion.to_baked(asset.splats, times)
    np.save(sys.argv[3], baked.offsets)
    assert "torch" not in [m for m in sys.modules if sys.modules[m] is not None]
""")


@pytest.mark.parametrize("suffix", [".usdc", ".glb"])
@pytest.mark.parametrize("frame", ["RUB", "RDF"])
def test_trained_field_survives_usd_and_gltf_and_rebakes_without_torch(tmp_path, suffix, frame):
    """RUB needs no frame change; RDF is turned into RUB on write, so the field comes back wrapped."""
    torch = pytest.importorskip("torch")
    from animus3d_io.frame import CoordinateFrame
    from animus3d_io.transforms import TransformedMotion
    from animus3d_train.motion_field import TorchMotionField

    module = TorchMotionField(tiny_config())
    means = torch.from_numpy(random_splats(0, 24, **IN_TINY_BOUNDS).means)
    opt = torch.optim.Adam(module.parameters(), lr=1e-2)
    for _ in range(3):
        opt.zero_grad()
        module(means, torch.tensor([0.5, 2.5], dtype=torch.float64)).dmeans.sum().backward()
        opt.step()
    field = module.to_field()
    splats = random_splats(0, 24, **IN_TINY_BOUNDS)
    asset = SplatAsset(splats, FieldDrivenMotion(field), Metadata(name="walk", fps=8.0, frame=frame))
    path = tmp_path / f"walk{suffix}"
    animus3d_io.save(asset, path)
    back = animus3d_io.load(path)
    motion = back.motion
    rotation = CoordinateFrame(frame).matrix_to(back.metadata.frame)
    if frame == "RUB":
        assert isinstance(motion, FieldDrivenMotion), type(motion)
    else:
        assert isinstance(motion, TransformedMotion) and isinstance(motion.inner, FieldDrivenMotion), type(motion)
        motion = motion.inner
    assert _bits_equal(motion.field, field)
    out = tmp_path / "offsets.npy"
    subprocess.run([sys.executable, "-c", NO_TORCH, str(path), "31", str(out)], check=True, cwd=REPO)
    with torch.no_grad():
        expected = module(means, torch.from_numpy(field.config.frame_times(31))).dmeans.numpy()
    np.testing.assert_allclose(np.load(out), expected @ rotation.T, atol=1e-5)
