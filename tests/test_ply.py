"""INRIA 3DGS PLY: round trips, the written layout (checked by plyfile and splat-transform),
metadata comments, extras, endpoints and atomic saves."""

from __future__ import annotations

import csv
import json
import subprocess
import tempfile
import warnings
from pathlib import Path

import blake3
import numpy as np
import pytest
from hypothesis import given, settings
from plyfile import PlyData, PlyElement

import animus3d_io
from animus3d_io import Metadata, SplatAsset, Splats, validate
from animus3d_io.activations import log_scale, logit
from animus3d_io.errors import FormatError
from animus3d_io.formats import ply
from animus3d_io.transforms import convert_frame
from tests.strategies import assets, random_asset, random_splats

EPS = 2.0**-24
TINY = float(np.finfo(np.float32).tiny)
ROOT = Path(__file__).resolve().parents[1]
SPLAT_TRANSFORM = ROOT / "tools/node/node_modules/@playcanvas/splat-transform/bin/cli.mjs"


def inria_names(degree: int) -> list[str]:
    rest = [f"f_rest_{j}" for j in range(3 * ((degree + 1) ** 2 - 1))]
    return [
        "x",
        "y",
        "z",
        "nx",
        "ny",
        "nz",
        "f_dc_0",
        "f_dc_1",
        "f_dc_2",
        *rest,
        "opacity",
        "scale_0",
        "scale_1",
        "scale_2",
        "rot_0",
        "rot_1",
        "rot_2",
        "rot_3",
    ]


def assert_round_trip(got: Splats, want: Splats) -> None:
    """The tolerance table of docs/formats/ply.md: exact where nothing is activated, else
    within float32 rounding of the raw value pushed through the activation."""
    np.testing.assert_array_equal(got.means, want.means)
    np.testing.assert_array_equal(got.sh, want.sh)
    np.testing.assert_allclose(got.quats, want.quats, rtol=0, atol=4 * EPS)
    s = want.scales.astype(np.float64)
    tol = 2 * EPS * s * (np.abs(np.log(np.maximum(s, TINY))) + 1) + 2 * TINY
    assert np.all(np.abs(got.scales - s) <= tol), np.max(np.abs(got.scales - s) - tol)
    a = want.opacities.astype(np.float64)
    x = np.abs(logit(a).astype(np.float64))
    tol = 2 * EPS * (a * (1 - a) * (x + 1) + a) + 2 * TINY
    assert np.all(np.abs(got.opacities - a) <= tol), np.max(np.abs(got.opacities - a) - tol)
    assert set(got.extras) == set(want.extras)
    for k, v in want.extras.items():
        assert got.extras[k].dtype == v.dtype, k
        np.testing.assert_array_equal(got.extras[k], v)


def assert_raw_layout(path: Path, s: Splats, text: bool = False) -> None:
    """Check a written file with plyfile, independently of our reader: names, types, raw values."""
    data = PlyData.read(str(path))
    assert data.text is text and (text or data.byte_order == "<")
    v = data["vertex"].data
    names = inria_names(s.sh_degree)
    assert list(v.dtype.names) == names + [n for n in s.extras if n not in ("nx", "ny", "nz")]
    assert all(v.dtype[n] == np.dtype("<f4") for n in names)
    for i, axis in enumerate("xyz"):
        np.testing.assert_array_equal(v[axis], s.means[:, i])
    k = s.sh.shape[1]
    for c in range(3):
        np.testing.assert_array_equal(v[f"f_dc_{c}"], s.sh[:, 0, c])
        for kk in range(1, k):  # channel-major f_rest
            np.testing.assert_array_equal(v[f"f_rest_{c * (k - 1) + kk - 1}"], s.sh[:, kk, c])
    np.testing.assert_array_equal(v["opacity"], logit(s.opacities))
    raw_scale = log_scale(s.scales)
    for i in range(3):
        np.testing.assert_array_equal(v[f"scale_{i}"], raw_scale[:, i])
    for i in range(4):
        np.testing.assert_array_equal(v[f"rot_{i}"], s.quats[:, i])
    for n in ("nx", "ny", "nz"):
        np.testing.assert_array_equal(v[n], s.extras.get(n, np.zeros(s.count, np.float32)))
    for n, values in s.extras.items():
        assert v.dtype[n].newbyteorder("=") == values.dtype, n
        np.testing.assert_array_equal(v[n], values)


# -------------------------------------------------------------------------- the real fixture
def test_mipsplatting_donut_loads_validates_and_round_trips(donut_ply: Path, tmp_path: Path) -> None:
    asset = animus3d_io.load(donut_ply)
    assert asset.count == 45_624 and asset.splats.sh_degree == 0
    assert asset.metadata.frame.code == "RDF" and asset.metadata.provenance["format"] == "ply"
    # the file's name and a hash of its bytes, never the local path (outputs are shared)
    assert asset.metadata.provenance["source"] == donut_ply.name
    assert asset.metadata.provenance["source_blake3"] == blake3.blake3(donut_ply.read_bytes()).hexdigest()
    assert str(donut_ply.parent) not in json.dumps(asset.metadata.provenance)
    assert validate(asset) == [] and ply.validate_file(donut_ply) == []
    raw = PlyData.read(str(donut_ply))["vertex"].data
    np.testing.assert_array_equal(asset.splats.means[:, 1], raw["y"])
    np.testing.assert_allclose(
        asset.splats.opacities, 1 / (1 + np.exp(-raw["opacity"].astype(np.float64))), rtol=1e-6, atol=1e-7
    )
    out = tmp_path / "donut.ply"
    assert animus3d_io.save(asset, out) == [out]
    assert_raw_layout(out, asset.splats)
    again = animus3d_io.load(out)
    assert_round_trip(again.splats, asset.splats)
    assert again.splats.extras == {}  # our zero normals are filler, not data
    # positions, colours and normals are bit-exact through a second PLY -> PLY pass
    out2 = tmp_path / "donut2.ply"
    animus3d_io.save(again, out2)
    a, b = (PlyData.read(str(p))["vertex"].data for p in (out, out2))
    for name in ("x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"):
        np.testing.assert_array_equal(a[name], b[name])


# -------------------------------------------------------------------------- random round trips
@settings(max_examples=25, deadline=None)
@given(asset=assets(animated=False))
def test_random_assets_round_trip_binary_and_ascii(asset: SplatAsset) -> None:
    """By default the file holds the asset in RDF (what PLY consumers assume); frame="asset" keeps its own."""
    rdf = convert_frame(asset, "RDF")
    with tempfile.TemporaryDirectory() as tmp:
        for ascii_, frame in ((False, "RDF"), (True, "RDF"), (False, "asset")):
            want = rdf if frame == "RDF" else asset
            path = Path(tmp) / f"a{int(ascii_)}{frame}.ply"
            animus3d_io.save(asset, path, ascii=ascii_, frame=frame)
            got = animus3d_io.load(path)
            assert_round_trip(got.splats, want.splats)
            assert got.metadata.frame == want.metadata.frame
            assert got.metadata.color_space == asset.metadata.color_space
            assert got.metadata.name == (asset.metadata.name or path.stem)
            assert_raw_layout(path, want.splats, text=ascii_)


@pytest.mark.parametrize("degree", [0, 1, 2, 3])
def test_sh_layout_is_channel_major_for_every_degree(degree: int, tmp_path: Path, rng) -> None:
    s = random_splats(rng, 7, degree, extras=True)
    path = tmp_path / "s.ply"
    ply.write_splats(s, path)
    assert_raw_layout(path, s)
    got, _ = ply.read_splats(path)
    assert got.sh_degree == degree
    assert_round_trip(got, s)


def test_endpoints_alpha_0_1_and_sigma_0(tmp_path: Path) -> None:
    s = Splats.empty(3).replace(
        opacities=np.array([0.0, 1.0, 0.5], np.float32), scales=np.array([[0, 1, 1], [1, 0, 1], [1, 1, 0]], np.float32)
    )
    path = tmp_path / "e.ply"
    ply.write_splats(s, path)
    raw = PlyData.read(str(path))["vertex"].data
    assert np.all(np.isfinite([raw["opacity"], raw["scale_0"], raw["scale_1"], raw["scale_2"]]))
    got, _ = ply.read_splats(path)
    assert 0 < got.opacities[0] <= TINY  # α=0 → the smallest normal float32
    assert got.opacities[1] == np.nextafter(np.float32(1), np.float32(0))  # α=1 → one ulp below 1
    assert np.all((got.scales > 0) & (got.scales <= TINY * (1 + 1e-6)) == (s.scales == 0))
    assert_round_trip(got, s)


# -------------------------------------------------------------------------- foreign layouts
def _plyfile_write(path: Path, columns: dict[str, np.ndarray], text: bool = False, byte_order: str = "<") -> None:
    arr = np.empty(len(next(iter(columns.values()))), [(k, v.dtype.str) for k, v in columns.items()])
    for k, v in columns.items():
        arr[k] = v
    PlyData([PlyElement.describe(arr, "vertex")], text=text, byte_order=byte_order).write(str(path))


def _raw_columns(s: Splats) -> dict[str, np.ndarray]:
    cols = {"x": s.means[:, 0], "y": s.means[:, 1], "z": s.means[:, 2]}
    k = s.sh.shape[1]
    for c in range(3):
        cols[f"f_dc_{c}"] = s.sh[:, 0, c]
    for c in range(3):
        for kk in range(1, k):
            cols[f"f_rest_{c * (k - 1) + kk - 1}"] = s.sh[:, kk, c]
    cols["opacity"] = logit(s.opacities)
    for i in range(3):
        cols[f"scale_{i}"] = log_scale(s.scales)[:, i]
    for i in range(4):
        cols[f"rot_{i}"] = (s.quats[:, i] * 3.0).astype(np.float32)  # unnormalised on purpose
    return cols


def test_any_property_order_mixed_types_and_extras(tmp_path: Path, rng) -> None:
    s = random_splats(rng, 9, 2)
    cols = _raw_columns(s)
    order = list(cols)
    rng.shuffle(order)
    cols = {k: cols[k] for k in order}
    cols["x"] = cols["x"].astype(np.float64)  # double is a float type too
    cols["red"] = np.arange(9, dtype=np.uint8)
    cols["filter_3D"] = np.linspace(0, 1, 9).astype(np.float32)
    cols["nx"] = np.ones(9, np.float32)
    path = tmp_path / "mixed.ply"
    _plyfile_write(path, cols)
    got, _ = ply.read_splats(path)
    want = s.replace(extras={"red": cols["red"], "filter_3D": cols["filter_3D"], "nx": cols["nx"]})
    assert list(got.extras) == [n for n in order + ["red", "filter_3D", "nx"] if n in want.extras]
    assert_round_trip(got, want)
    # extras go back out with their dtype, after the core properties
    out = tmp_path / "out.ply"
    ply.write_splats(got, out)
    assert_raw_layout(out, got)


def test_normals_are_kept_as_extras_and_written_in_their_slot(tmp_path: Path, rng) -> None:
    s = random_splats(rng, 5, 0)
    normals = {n: rng.normal(size=5).astype(np.float32) for n in ("nx", "ny", "nz")}
    cols = _raw_columns(s)
    cols = {"x": cols.pop("x"), "y": cols.pop("y"), "z": cols.pop("z"), **normals, **cols}
    path = tmp_path / "n.ply"
    _plyfile_write(path, cols)
    got, _ = ply.read_splats(path)
    assert set(got.extras) == {"nx", "ny", "nz"}
    out = tmp_path / "n2.ply"
    ply.write_splats(got, out)
    assert_raw_layout(out, got)
    again, _ = ply.read_splats(out)
    assert_round_trip(again, got)


@pytest.mark.parametrize("encoding", ["big-endian", "ascii"])
def test_plyfile_written_variants_read_like_little_endian(encoding: str, tmp_path: Path, rng) -> None:
    s = random_splats(rng, 11, 3)
    le, other = tmp_path / "le.ply", tmp_path / "other.ply"
    _plyfile_write(le, _raw_columns(s))
    order = ">" if encoding == "big-endian" else "<"
    _plyfile_write(other, _raw_columns(s), text=encoding == "ascii", byte_order=order)
    a, _ = ply.read_splats(le)
    b, header = ply.read_splats(other)
    assert header.encoding == ("ascii" if encoding == "ascii" else "binary_big_endian")
    assert a.allclose(b, rtol=0, atol=0)


def test_extra_dtypes_are_mapped_or_refused(tmp_path: Path, rng) -> None:
    s = random_splats(rng, 4, 0).replace(
        extras={
            "flag": np.array([True, False, True, True]),
            "half": np.ones(4, np.float16),
            "id": np.arange(4, dtype=np.int64),
            "vec": np.ones((4, 2), np.float32),
        }
    )
    ply.write_splats(s, tmp_path / "x.ply")
    got, _ = ply.read_splats(tmp_path / "x.ply")
    assert {k: v.dtype.str[1:] for k, v in got.extras.items()} == {
        "flag": "u1",
        "half": "f4",
        "id": "i4",
        "vec_0": "f4",
        "vec_1": "f4",
    }
    big = s.replace(extras={"id": np.array([0, 1, 2**40, 3], np.int64)})
    with pytest.raises(FormatError, match=r"row 2: property \"extras\['id'\]\": value 1099511627776: does not fit"):
        ply.write_splats(big, tmp_path / "y.ply")
    clash = s.replace(extras={"opacity": np.ones(4, np.float32)})
    with pytest.raises(FormatError, match=r"extras\['opacity'\].*clashes with a core"):
        ply.write_splats(clash, tmp_path / "z.ply")


# -------------------------------------------------------------------------- metadata
def test_frame_and_colour_space_comments(tmp_path: Path, rng) -> None:
    asset = SplatAsset(
        random_splats(rng, 3, 0),
        metadata=Metadata(name='walk "1"\nb', frame="RUB", color_space="lin_rec709_display", meters_per_unit=0.01),
    )
    path = tmp_path / "c.ply"
    animus3d_io.save(asset, path, frame="asset")
    comments = PlyData.read(str(path)).comments
    assert "animus3d frame RUB" in comments and "animus3d color_space lin_rec709_display" in comments
    got = animus3d_io.load(path)
    assert (got.metadata.frame.code, got.metadata.color_space, got.metadata.meters_per_unit, got.metadata.name) == (
        "RUB",
        "lin_rec709_display",
        0.01,
        'walk "1"\nb',
    )
    assert animus3d_io.load(path, assume_frame="RFU").metadata.frame.code == "RFU"  # the caller knows better
    foreign = tmp_path / "foreign.ply"
    _plyfile_write(foreign, _raw_columns(asset.splats))
    assert animus3d_io.load(foreign).metadata.frame.code == "RDF"


def test_animated_asset_to_single_ply_warns_that_the_motion_is_left_out(tmp_path: Path) -> None:
    asset = random_asset(n=4, frames=2)
    with pytest.warns(UserWarning, match="motion .*baked.* is not written|ply-sequence"):
        animus3d_io.save(asset, tmp_path / "a.ply")
    assert animus3d_io.load(tmp_path / "a.ply").motion is None


def test_describe_and_validate_file(tmp_path: Path, rng) -> None:
    s = random_splats(rng, 6, 3, extras=True)
    path = tmp_path / "d.ply"
    ply.write_splats(s, path)
    info = ply.describe(path)
    assert info["ply encoding"] == "binary_little_endian 1.0"
    assert info["ply properties"].startswith("x y z nx ny nz f_dc_0..2 f_rest_0..44 opacity scale_0..2 rot_0..3")
    assert info["ply sh degree"] == "3" and info["ply extras"] == "red filter_3D"
    assert ply.validate_file(path) == []


# -------------------------------------------------------------------------- atomic save
def test_failed_write_leaves_the_old_file_and_no_temporaries(tmp_path: Path, monkeypatch, rng) -> None:
    target = tmp_path / "keep.ply"
    target.write_bytes(b"old contents")
    big = random_splats(rng, 20_000, 1)  # several chunks
    calls = []
    real = ply._write_rows

    def failing(fh, rows):
        calls.append(len(rows))
        if len(calls) == 2:
            raise OSError("disk full (simulated)")
        real(fh, rows)

    monkeypatch.setattr(ply, "_write_rows", failing)
    with pytest.raises(OSError, match="simulated"):
        animus3d_io.save(SplatAsset(big), target)
    assert len(calls) == 2  # bytes had been written before the failure
    assert target.read_bytes() == b"old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.ply"]


# -------------------------------------------------------------------------- splat-transform
@pytest.mark.node
def test_splat_transform_reads_our_ply(tmp_path: Path, rng) -> None:
    if not SPLAT_TRANSFORM.exists():
        pytest.skip("splat-transform not installed (npm ci --prefix tools/node)")
    s = random_splats(rng, 12, 2, extras=True)
    ours = tmp_path / "ours.ply"
    ply.write_splats(s, ours)
    csv_path, ply_path = tmp_path / "st.csv", tmp_path / "st.ply"
    for out in (csv_path, ply_path):
        subprocess.run(
            ["node", str(SPLAT_TRANSFORM), "-q", "-w", str(ours), str(out)], check=True, timeout=60, capture_output=True
        )
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    raw = PlyData.read(str(ours))["vertex"].data
    assert len(rows) == s.count
    for name in raw.dtype.names:
        np.testing.assert_array_equal(
            np.array([float(r[name]) for r in rows], np.float32), raw[name].astype(np.float32), err_msg=name
        )
    theirs, _ = ply.read_splats(ply_path)  # their writer reorders properties: ours reads it back
    assert theirs.allclose(ply.read_splats(ours)[0].replace(extras=theirs.extras), rtol=0, atol=0)
    assert np.array_equal(theirs.extras["red"], s.extras["red"])


def test_no_warning_when_reading_our_own_files(tmp_path: Path, rng) -> None:
    path = tmp_path / "w.ply"
    ply.write_splats(random_splats(rng, 3, 1), path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ply.read(path)
