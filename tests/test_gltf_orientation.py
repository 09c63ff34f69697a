"""The glTF writer's ``orientation`` option: glTF's placement (default) or splat-transform's.

By default the asset is placed as glTF defines (+Y up, its front facing +Z): an RDF (3DGS) asset
is turned 180° about X. ``orientation="splat-transform"`` turns that result a further 180° about
+Y, which for RDF data is splat-transform's 180° turn about Z. These tests hold the numbers to
exactly that turn (positions, quaternions, SH of every degree, baked frames), check that scales,
opacities and times do not change, and that ``to_frame="source"`` reads the asset back. That the
result equals the GLB splat-transform itself writes is in ``tests/test_other_tools_fixtures.py``;
what three.js and Babylon.js show of both is in ``tests/test_web_renderers.py``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io import CoordinateFrame, SplatAsset
from animus3d_io.errors import OptionError
from animus3d_io.formats import gltf
from animus3d_io.formats.gltf.container import read_document
from animus3d_io.transforms import rotate_sh, transform_quats
from tests.strategies import random_asset

RY = np.diag([-1.0, 1.0, -1.0])
"""180° about +Y: what the option adds to glTF's placement."""
RZ = np.diag([-1.0, -1.0, 1.0])
"""180° about Z: splat-transform's turn of RDF data (= RY · RX, RX being our RDF → RUB)."""


def _asset(frames: int, frame: str = "RDF", degree: int = 3) -> SplatAsset:
    a = random_asset(seed=5, n=40, sh_degree=degree, frames=frames)
    return a.replace(metadata=a.metadata.replace(frame=CoordinateFrame(frame)))


def _same_rotation(got: np.ndarray, want: np.ndarray) -> None:
    """Quaternions ``[..., 4]`` equal up to sign, exactly (a 180° turn about an axis only permutes
    and negates components)."""
    flip = np.sum(got.astype(np.float64) * want, axis=-1) < 0
    np.testing.assert_array_equal(np.where(flip[..., None], -got, got), want)


def _vendor(path: Path) -> dict:
    doc, _ = read_document(path)
    return doc["extensions"]["ANIMUS3D_splat_asset"]


@pytest.mark.parametrize("frame", ["RDF", "RUB", "RFU"])
@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_option_is_a_180_degree_turn_about_y_of_the_default(tmp_path: Path, frame: str, degree: int) -> None:
    asset = _asset(0, frame, degree)
    animus3d_io.save(asset, tmp_path / "d.glb")
    animus3d_io.save(asset, tmp_path / "s.glb", orientation="splat-transform")
    d, s = animus3d_io.load(tmp_path / "d.glb"), animus3d_io.load(tmp_path / "s.glb")
    assert d.metadata.frame.code == s.metadata.frame.code == "RUB"  # both are glTF files, read as such
    np.testing.assert_array_equal(s.splats.means, d.splats.means * [-1, 1, -1])
    _same_rotation(s.splats.quats, transform_quats(d.splats.quats, RY))
    np.testing.assert_array_equal(s.splats.sh, rotate_sh(d.splats.sh, RY))
    np.testing.assert_array_equal(s.splats.scales, d.splats.scales)
    np.testing.assert_array_equal(s.splats.opacities, d.splats.opacities)
    if degree:  # the SH really change: odd bands in x or z flip sign
        assert not np.array_equal(s.splats.sh, d.splats.sh)
    assert gltf.validate_file(tmp_path / "s.glb") == []
    assert _vendor(tmp_path / "s.glb")["orientation"] == "splat-transform"
    assert "orientation" not in _vendor(tmp_path / "d.glb")  # the default writes what it always wrote


def test_rdf_data_is_turned_180_degrees_about_z_as_splat_transform_does(tmp_path: Path) -> None:
    asset = _asset(0)
    animus3d_io.save(asset, tmp_path / "s.glb", orientation="splat-transform")
    s = animus3d_io.load(tmp_path / "s.glb")
    src = asset.splats
    np.testing.assert_array_equal(s.splats.means, src.means * [-1, -1, 1])
    _same_rotation(s.splats.quats, transform_quats(src.quats, RZ))
    np.testing.assert_array_equal(s.splats.sh, rotate_sh(src.sh, RZ))
    # and the default is glTF's RDF → RUB: 180° about X
    animus3d_io.save(asset, tmp_path / "d.glb")
    np.testing.assert_array_equal(animus3d_io.load(tmp_path / "d.glb").splats.means, src.means * [1, -1, -1])


@pytest.mark.parametrize("animation", ["flipbook", "morph"])
def test_animated_frames_turn_alike_and_source_reads_back(tmp_path: Path, animation: str) -> None:
    asset = _asset(3)
    animus3d_io.save(asset, tmp_path / "d.glb", animation=animation)
    animus3d_io.save(asset, tmp_path / "s.glb", animation=animation, orientation="splat-transform")
    d, s = animus3d_io.load(tmp_path / "d.glb"), animus3d_io.load(tmp_path / "s.glb")
    bd, bs = d.baked_motion(), s.baked_motion()
    np.testing.assert_array_equal(bs.times, bd.times)
    np.testing.assert_allclose(bs.offsets, bd.offsets * [-1, 1, -1], rtol=0, atol=0)
    _same_rotation(bs.quats, transform_quats(bd.quats, RY))
    np.testing.assert_array_equal(bs.scales, bd.scales)
    np.testing.assert_array_equal(bs.opacities, bd.opacities)
    back = animus3d_io.load(tmp_path / "s.glb", to_frame="source")  # undoes the turn, then RUB → RDF
    again = animus3d_io.load(tmp_path / "d.glb", to_frame="source")
    assert back.metadata.frame.code == "RDF"
    np.testing.assert_array_equal(back.splats.means, again.splats.means)
    np.testing.assert_array_equal(back.splats.sh, again.splats.sh)
    np.testing.assert_array_equal(back.baked_motion().offsets, again.baked_motion().offsets)
    np.testing.assert_allclose(back.splats.means, asset.splats.means, rtol=0, atol=1e-7)


def test_a_motion_field_reads_back_to_its_source(tmp_path: Path) -> None:
    field_mod = pytest.importorskip(
        "animus3d_io.field", reason="the motion-field module is not installed", exc_type=ImportError
    )
    from tests.test_gltf import _small_field_kwargs, make_asset

    splats = make_asset(13, n=30, frames=0).splats
    config = field_mod.MotionFieldConfig(**_small_field_kwargs(field_mod, splats))
    field = field_mod.MotionField.initial(config, seed=1)
    rng = np.random.default_rng(0)
    field = field_mod.MotionField(
        config, {k: (v + rng.normal(scale=0.05, size=v.shape)).astype(np.float32) for k, v in field.arrays.items()}
    )
    asset = SplatAsset(
        splats,
        field_mod.FieldDrivenMotion(field),
        animus3d_io.Metadata(name="f", fps=4.0, frame="RDF", time_range=config.time_range),
    )
    animus3d_io.save(asset, tmp_path / "f.glb", orientation="splat-transform")
    want = asset.baked_motion()
    glb = animus3d_io.load(tmp_path / "f.glb")  # as a glTF viewer sees it: RDF turned 180° about Z
    np.testing.assert_allclose(
        glb.motion.to_baked(glb.splats, want.times).offsets, want.offsets * [-1, -1, 1], atol=1e-5
    )
    back = animus3d_io.load(tmp_path / "f.glb", to_frame="source")
    np.testing.assert_allclose(back.motion.to_baked(back.splats, want.times).offsets, want.offsets, atol=1e-5)


def test_the_option_is_typed_and_named_in_errors(tmp_path: Path) -> None:
    asset = _asset(0)
    animus3d_io.save(asset, tmp_path / "a.glb", orientation="SPLAT-TRANSFORM")  # choices match case-insensitively
    assert _vendor(tmp_path / "a.glb")["orientation"] == "splat-transform"
    with pytest.raises(OptionError, match=r"orientation.*gltf\|splat-transform"):
        animus3d_io.save(asset, tmp_path / "b.glb", orientation="playcanvas")
    assert gltf.GltfWriteOptions.parse({"orientation": "gltf"}).orientation == "gltf"
    text = json.dumps(_vendor(tmp_path / "a.glb"))
    assert '"sourceFrame": "RDF"' in text
