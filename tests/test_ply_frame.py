"""PLY for other tools: files hold RDF (the 3DGS/COLMAP frame every PLY consumer assumes) unless frame="asset".

plyfile is the independent reader: a Y-up (RUB) asset saved as PLY must hold convert_frame(asset, "RDF")'s
raw values, so SuperSplat and Spark show it the right way up.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

import animus3d_io
from animus3d_io.cli.main import main
from animus3d_io.formats.ply_options import PlySequenceWriteOptions, PlyWriteOptions
from animus3d_io.transforms import convert_frame
from tests.strategies import random_asset
from tests.test_ply import assert_raw_layout, assert_round_trip


def _in(asset, frame: str):
    return asset.replace(metadata=asset.metadata.replace(frame=frame))


def _means(path: Path) -> np.ndarray:
    v = PlyData.read(str(path))["vertex"].data
    return np.stack([v["x"], v["y"], v["z"]], axis=1)


@pytest.mark.parametrize("ascii_", [False, True])
def test_y_up_asset_is_written_in_rdf(tmp_path: Path, ascii_: bool) -> None:
    asset = _in(random_asset(seed=5, n=12, sh_degree=3), "RUB")
    path = tmp_path / "walk.ply"
    animus3d_io.save(asset, path, ascii=ascii_)
    want = convert_frame(asset, "RDF").splats
    np.testing.assert_array_equal(_means(path), want.means)
    assert not np.allclose(_means(path), asset.splats.means)  # the data really was turned
    assert_raw_layout(path, want, text=ascii_)  # quaternions and every SH band too, raw, read by plyfile
    comments = PlyData.read(str(path)).comments
    assert "animus3d frame RDF" in comments and "animus3d frame RUB" not in comments


def test_round_trip_of_a_y_up_asset_gives_equal_positions_in_a_common_frame(tmp_path: Path) -> None:
    asset = _in(random_asset(seed=6, n=20, sh_degree=2), "RUB")
    path = tmp_path / "a.ply"
    animus3d_io.save(asset, path)
    back = animus3d_io.load(path)
    assert back.metadata.frame.code == "RDF"  # what our comment says was written
    assert_round_trip(back.splats, convert_frame(asset, "RDF").splats)
    again = convert_frame(back, "RUB")
    np.testing.assert_array_equal(again.splats.means, asset.splats.means)
    np.testing.assert_allclose(again.splats.sh, asset.splats.sh, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.abs(np.sum(again.splats.quats * asset.splats.quats, axis=1)), 1.0, atol=1e-6)


def test_frame_asset_keeps_the_assets_own_frame(tmp_path: Path) -> None:
    asset = _in(random_asset(seed=7, n=8, sh_degree=1), "RFU")
    path = tmp_path / "a.ply"
    animus3d_io.save(asset, path, frame="asset")
    np.testing.assert_array_equal(_means(path), asset.splats.means)
    assert "animus3d frame RFU" in PlyData.read(str(path)).comments
    back = animus3d_io.load(path)
    assert back.metadata.frame.code == "RFU"
    assert_round_trip(back.splats, asset.splats)


def test_an_rdf_asset_is_written_unchanged(tmp_path: Path) -> None:
    asset = random_asset(seed=8, n=9, sh_degree=3, extras=True)
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    animus3d_io.save(asset, a)
    animus3d_io.save(asset, b, frame="asset")
    assert a.read_bytes() == b.read_bytes()


def test_normals_turn_with_the_frame(tmp_path: Path, rng) -> None:
    asset = _in(random_asset(seed=9, n=5, sh_degree=0), "RUB")
    normals = rng.normal(size=(5, 3)).astype(np.float32)
    extras = {"nx": normals[:, 0], "ny": normals[:, 1], "nz": normals[:, 2]}
    asset = asset.replace(splats=asset.splats.replace(extras=extras))
    path = tmp_path / "n.ply"
    animus3d_io.save(asset, path)
    v = PlyData.read(str(path))["vertex"].data
    m = asset.metadata.frame.matrix_to("RDF")
    np.testing.assert_array_equal(
        np.stack([v["nx"], v["ny"], v["nz"]], axis=1), (normals.astype(np.float64) @ m.T).astype(np.float32)
    )


def test_convert_usd_to_ply_writes_rdf(tmp_path: Path) -> None:
    """The issue: `animus3d convert walk.usdc walk.ply` wrote the Y-up data, so viewers showed it upside down."""
    usd = tmp_path / "walk.usdc"
    animus3d_io.save(_in(random_asset(seed=10, n=16, sh_degree=3), "RUB"), usd)
    source = animus3d_io.load(usd)
    assert source.metadata.frame.code == "RUB"
    out = tmp_path / "walk.ply"
    assert main(["--quiet", "convert", str(usd), str(out)]) == 0
    want = convert_frame(source, "RDF").splats
    np.testing.assert_array_equal(_means(out), want.means)
    assert_raw_layout(out, want)
    kept = tmp_path / "kept.ply"
    assert main(["--quiet", "convert", str(usd), str(kept), "--option", "frame=asset"]) == 0
    np.testing.assert_array_equal(_means(kept), source.splats.means)
    assert animus3d_io.load(kept).metadata.frame.code == "RUB"


def test_sequence_frames_are_written_in_rdf(tmp_path: Path) -> None:
    asset = _in(random_asset(seed=11, n=6, frames=3, sh_degree=1), "RUB")
    folder = tmp_path / "walk"
    animus3d_io.save(asset, folder)
    manifest = json.loads((folder / "sequence.json").read_text())
    assert manifest["frame"] == "RDF"
    rdf = convert_frame(asset, "RDF")
    np.testing.assert_array_equal(_means(folder / "canonical.ply"), rdf.splats.means)
    for k, entry in enumerate(manifest["frames"]):
        np.testing.assert_array_equal(_means(folder / entry["file"]), rdf.motion.frame_splats(k, rdf.splats).means)
        assert "animus3d frame RDF" in PlyData.read(str(folder / entry["file"])).comments
    back = convert_frame(animus3d_io.load(folder), "RUB")
    for k in range(3):
        np.testing.assert_allclose(
            back.motion.frame_splats(k, back.splats).means,
            asset.motion.frame_splats(k, asset.splats).means,
            rtol=0,
            atol=1e-6,
        )


def test_sequence_frame_asset_keeps_the_assets_frame(tmp_path: Path) -> None:
    asset = _in(random_asset(seed=12, n=4, frames=2, sh_degree=0), "RUB")
    folder = tmp_path / "walk"
    animus3d_io.save(asset, folder, frame="asset")
    assert json.loads((folder / "sequence.json").read_text())["frame"] == "RUB"
    np.testing.assert_array_equal(_means(folder / "frame_0001.ply"), asset.motion.frame_splats(1, asset.splats).means)
    assert animus3d_io.load(folder).metadata.frame.code == "RUB"


@pytest.mark.parametrize("cls", [PlyWriteOptions, PlySequenceWriteOptions])
def test_frame_option_is_parsed_and_documented(cls) -> None:
    assert cls().frame == "RDF"
    assert cls.parse({"frame": "rdf"}).frame == "RDF" and cls.parse({"frame": "Asset"}).frame == "asset"
    spec = {s.name: s for s in cls.specs()}["frame"]
    assert (spec.type, spec.default) == ("RDF|asset", "RDF") and "COLMAP" in spec.doc
