"""PLY sequences: round trips of baked motion, the manifest and its schema, baking of other
motions, the no-manifest hint, and atomic replacement of a sequence folder."""

from __future__ import annotations

import json
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from jsonschema import Draft202012Validator
from plyfile import PlyData

import animus3d_io
from animus3d_io import BakedMotion, SplatAsset, Splats
from animus3d_io.errors import FormatError
from animus3d_io.formats import ply, ply_sequence
from animus3d_io.transforms import convert_frame
from tests.strategies import assets, random_asset, random_baked_motion, random_splats
from tests.test_ply import EPS, TINY, assert_round_trip

SCHEMA = json.loads((Path(animus3d_io.__file__).parent / "schemas/sequence_manifest.schema.json").read_text())


def assert_motion_round_trip(got: SplatAsset, want: SplatAsset) -> None:
    assert_round_trip(got.splats, want.splats)
    gm, wm = got.motion, want.motion
    np.testing.assert_array_equal(gm.times, wm.times)
    assert set(gm.changing) <= set(wm.changing)  # unchanged attributes come back as None
    c = want.splats.means.astype(np.float64)
    for k in range(wm.num_frames):
        o = wm.offsets[k].astype(np.float64)
        tol = 2 * EPS * (np.abs(c) + np.abs(o)) + TINY
        assert np.all(np.abs(gm.offsets[k] - o) <= tol)
        g, w = gm.frame_splats(k, got.splats), wm.frame_splats(k, want.splats)
        assert_round_trip(g.replace(means=w.means), w)


@settings(max_examples=15, deadline=None)
@given(asset=assets(animated=True, max_n=6, max_frames=3))
def test_random_animated_assets_round_trip(asset: SplatAsset) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "seq"
        animus3d_io.save(asset, folder)
        got = animus3d_io.load(folder)
        want = convert_frame(asset, "RDF")  # the default: every PLY consumer assumes RDF
        assert_motion_round_trip(got, want)
        assert got.metadata.frame == want.metadata.frame
        assert got.metadata.color_space == asset.metadata.color_space
        mine = Path(tmp) / "mine"
        animus3d_io.save(asset, mine, frame="asset")
        got = animus3d_io.load(mine)
        assert_motion_round_trip(got, asset)
        assert got.metadata.frame == asset.metadata.frame


def test_layout_manifest_and_independent_frame_files(tmp_path: Path) -> None:
    asset = random_asset(n=8, frames=4, sh_degree=2, extras=True)
    folder = tmp_path / "walk"
    assert animus3d_io.save(asset, folder) == [folder]
    names = sorted(p.name for p in folder.iterdir())
    assert names == [
        "canonical.ply",
        "frame_0000.ply",
        "frame_0001.ply",
        "frame_0002.ply",
        "frame_0003.ply",
        "sequence.json",
    ]
    manifest = json.loads((folder / "sequence.json").read_text())
    assert list(Draft202012Validator(SCHEMA).iter_errors(manifest)) == []
    assert manifest["fps"] == 24.0 and manifest["frame"] == "RDF" and manifest["canonical"] == "canonical.ply"
    assert [f["time"] for f in manifest["frames"]] == asset.motion.times.tolist()
    for k, entry in enumerate(manifest["frames"]):  # each frame is a plain 3DGS PLY (plyfile reads it)
        v = PlyData.read(str(folder / entry["file"]))["vertex"].data
        frame = asset.motion.frame_splats(k, asset.splats)
        np.testing.assert_array_equal(v["x"], frame.means[:, 0])
        np.testing.assert_array_equal(v["rot_1"], frame.quats[:, 1])
        np.testing.assert_array_equal(v["red"], asset.splats.extras["red"])
    got = animus3d_io.load(folder / "sequence.json")  # the manifest path works too
    assert got.motion.changing == ("means", "quats", "scales", "opacities")
    assert got.metadata.provenance["format"] == "ply-sequence"
    assert_motion_round_trip(got, asset)


def test_only_changing_attributes_are_stored(tmp_path: Path, rng) -> None:
    s = random_splats(rng, 5, 1)
    motion = random_baked_motion(rng, s, frames=3, animate=("opacities",))
    animus3d_io.save(SplatAsset(s, motion), tmp_path / "seq")
    got = animus3d_io.load(tmp_path / "seq")
    assert got.motion.changing == ("means", "opacities")
    assert got.motion.quats is None and got.motion.scales is None


def test_static_asset_has_no_frames(tmp_path: Path, rng) -> None:
    asset = SplatAsset(random_splats(rng, 4, 0))
    animus3d_io.save(asset, tmp_path / "still")
    assert json.loads((tmp_path / "still/sequence.json").read_text())["frames"] == []
    got = animus3d_io.load(tmp_path / "still")
    assert got.motion is None
    assert_round_trip(got.splats, asset.splats)


class _WiggleField:
    """A stand-in for a motion field: any Motion (the whole protocol) that is not baked."""

    kind = "field"
    time_range = (0.0, 0.5)
    changing = ("means",)
    nbytes = 0

    def to_baked(self, canonical: Splats, times: np.ndarray | None = None) -> BakedMotion:
        times = np.arange(3) / 10.0 if times is None else np.asarray(times)
        offsets = np.stack([np.full((canonical.count, 3), 0.1 * t, np.float32) for t in times])
        return BakedMotion(times=times, offsets=offsets)

    def sample(self, t: float, canonical: Splats) -> Splats:
        return canonical.replace(means=canonical.means + np.float32(0.1 * t))

    def validate(self, n: int) -> list:
        return []


def test_non_baked_motion_is_baked_with_a_warning(tmp_path: Path, rng) -> None:
    asset = SplatAsset(random_splats(rng, 4, 0), _WiggleField())
    asset = asset.replace(metadata=asset.metadata.replace(fps=10.0, time_range=(0.0, 0.5)))
    with pytest.warns(UserWarning, match=r"'field' motion was baked to 6 frames \(10 fps\)"):
        animus3d_io.save(asset, tmp_path / "seq")
    got = animus3d_io.load(tmp_path / "seq")
    assert got.motion.num_frames == 6 and got.metadata.fps == 10.0
    np.testing.assert_allclose(got.motion.offsets[5], 0.05, rtol=1e-6)


def test_canonical_may_be_omitted_and_frame_overridden(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(n=3, frames=2, sh_degree=0), folder)
    data = json.loads((folder / "sequence.json").read_text())
    del data["canonical"]
    (folder / "canonical.ply").unlink()
    (folder / "sequence.json").write_text(json.dumps(data))
    got = animus3d_io.load(folder, assume_frame="RUB")
    assert got.metadata.frame.code == "RUB"
    np.testing.assert_array_equal(got.motion.offsets[0], 0.0)  # the first frame is the canonical


def test_frames_may_not_change_colour_unless_asked(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    asset = random_asset(n=4, frames=2, sh_degree=1)
    animus3d_io.save(asset, folder)
    recoloured = asset.splats.replace(sh=asset.splats.sh + np.float32(0.5))
    ply.write_splats(asset.motion.frame_splats(1, recoloured), folder / "frame_0001.ply")
    with pytest.raises(
        FormatError,
        match=r"frame_0001\.ply: element 'vertex': row 0: property 'f_dc_0': "
        r"frame 1: colour \(SH\) differs",
    ):
        animus3d_io.load(folder)
    with pytest.warns(UserWarning, match="the canonical's values are kept"):
        got = ply_sequence.read(folder, varying="canonical")
    np.testing.assert_array_equal(got.splats.sh, asset.splats.sh)


def test_folder_without_manifest_gets_a_valid_template(tmp_path: Path, rng) -> None:
    folder = tmp_path / "foreign"
    folder.mkdir()
    base = random_splats(rng, 2, 0)
    for k in range(3):  # another tool's export: the same splats, moving
        ply.write_splats(base.replace(means=base.means + np.float32(k)), folder / f"t{k}.ply")
    with pytest.raises(FormatError, match=r"foreign: no sequence\.json in this folder \(3 \.ply files found\)") as err:
        animus3d_io.load(folder)
    hint = "like this (its JSON Schema ships with the package: animus3d_io/schemas/sequence_manifest.schema.json):\n"
    template = json.loads(str(err.value).split(hint, 1)[1])
    assert (Path(animus3d_io.__file__).parent / "schemas" / "sequence_manifest.schema.json").is_file()  # it does
    assert list(Draft202012Validator(SCHEMA).iter_errors(template)) == []
    (folder / "sequence.json").write_text(json.dumps(template))  # the hint works as written
    assert animus3d_io.load(folder).motion.num_frames == 3


def test_refuses_to_replace_a_folder_that_is_not_a_sequence(tmp_path: Path) -> None:
    folder = tmp_path / "docs"
    folder.mkdir()
    (folder / "thesis.tex").write_text("precious")
    with pytest.raises(
        FormatError,
        match=r"docs: the folder holds files that are not part of a PLY sequence "
        r"\(thesis\.tex\)",
    ):
        animus3d_io.save(random_asset(n=2, frames=1), folder)
    assert (folder / "thesis.tex").read_text() == "precious"


def test_failed_write_leaves_the_old_sequence_and_no_temporaries(tmp_path: Path, monkeypatch) -> None:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(seed=1, n=4, frames=2), folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    calls = []
    real = ply._write_rows

    def failing(fh, rows):
        calls.append(1)
        if len(calls) == 3:  # canonical and frame 0 written, frame 1 fails
            raise OSError("disk full (simulated)")
        real(fh, rows)

    monkeypatch.setattr(ply, "_write_rows", failing)
    with pytest.raises(OSError, match="simulated"):
        animus3d_io.save(random_asset(seed=2, n=6, frames=3), folder)
    assert len(calls) == 3
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seq"]


def test_replacing_a_previous_sequence_drops_its_old_frames(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(n=3, frames=4), folder)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        animus3d_io.save(random_asset(n=3, frames=2), folder)
    assert animus3d_io.load(folder).motion.num_frames == 2
    assert not (folder / "frame_0003.ply").exists()


def test_validate_file_lists_problems_of_every_frame(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(n=4, frames=3, sh_degree=0), folder)
    assert ply_sequence.validate_file(folder) == []
    for k in (0, 2):
        frame = ply.read_splats(folder / f"frame_000{k}.ply")[0]
        raw = frame.means.copy()
        raw[1, 0] = np.nan
        ply.write_splats(frame.replace(means=raw), folder / f"frame_000{k}.ply")
    found = {(p.attribute, p.index) for p in ply_sequence.validate_file(folder)}
    assert found == {("frame_0000.ply:vertex.x", 1), ("frame_0002.ply:vertex.x", 1)}
    (folder / "frame_0001.ply").write_bytes(b"")
    (folder / "canonical.ply").unlink()
    [problem] = ply_sequence.validate_file(folder)
    assert problem.attribute == "sequence.json" and "'/canonical'" in problem.message
