"""USD round trips through our own reader: static/animated, SH 0–3, usda/usdc/usdz, options,
frames, files from other tools (no default prim, half only, parent xform, several prims),
the Points fallback, motion fields, and the located refusals."""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import animus3d_io as a3
from animus3d_io import BakedMotion, FormatError, Metadata, SplatAsset

from .strategies import PROVENANCE, offsets_tolerance, random_asset

pxr = pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, UsdVol, Vt  # noqa: E402

usd = pytest.importorskip("animus3d_io.formats.usd")

SUFFIXES = (".usda", ".usdc", ".usdz")
USD = {"frame": "RUB", "provenance": PROVENANCE}
"""What these tests build by default: USD's own frame (nothing is converted on write, so values
compare bit for bit) and a nested provenance that the metadata must carry."""


def assert_same_asset(got: SplatAsset, want: SplatAsset) -> None:
    """Canonical splats bit for bit, frames to float32 rounding of the positions, times exact."""
    for name in ("means", "quats", "scales", "opacities", "sh"):
        np.testing.assert_array_equal(getattr(got.splats, name), getattr(want.splats, name), err_msg=name)
    assert set(got.splats.extras) == set(want.splats.extras)
    for key, value in want.splats.extras.items():
        assert got.splats.extras[key].dtype == value.dtype
        np.testing.assert_array_equal(got.splats.extras[key], value)
    assert got.metadata == want.metadata
    if want.motion is None:
        assert got.motion is None
        return
    g, w = got.baked_motion(), want.baked_motion()
    np.testing.assert_array_equal(g.times, w.times)
    np.testing.assert_allclose(g.offsets, w.offsets, rtol=0, atol=offsets_tolerance(want))
    for name in ("quats", "scales", "opacities"):
        if getattr(w, name) is None:
            assert getattr(g, name) is None, name
        else:
            np.testing.assert_array_equal(getattr(g, name), getattr(w, name), err_msg=name)


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("frames", [0, 4])
def test_round_trip(tmp_path: Path, suffix: str, degree: int, frames: int) -> None:
    asset = random_asset(seed=degree * 10 + frames, sh_degree=degree, frames=frames, **USD)
    path = tmp_path / f"walk{suffix}"
    a3.save(asset, path)
    assert_same_asset(a3.load(path), asset)


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 12),
    degree=st.integers(0, 3),
    frames=st.integers(0, 4),
    animate=st.sets(st.sampled_from(["quats", "scales", "opacities"])),
    suffix=st.sampled_from([".usda", ".usdc"]),
)
def test_round_trip_random(tmp_path_factory, seed, n, degree, frames, animate, suffix) -> None:
    asset = random_asset(seed=seed, n=n, sh_degree=degree, frames=frames, animate=tuple(animate), **USD)
    path = tmp_path_factory.mktemp("h") / f"a{suffix}"
    a3.save(asset, path)
    assert_same_asset(a3.load(path), asset)


def test_irregular_times_and_no_fps_restored_exactly(tmp_path: Path) -> None:
    times = np.array([0.0, 0.1, 0.1 + 1e-7, 0.37, 1 / 3])
    times.sort()
    asset = random_asset(seed=3, frames=5, fps=None, times=times, **USD)
    path = tmp_path / "odd.usdc"
    a3.save(asset, path)
    got = a3.load(path)
    assert got.metadata.fps is None
    np.testing.assert_array_equal(got.motion.times, times)


def test_extras_round_trip_every_dtype(tmp_path: Path) -> None:
    asset = random_asset(seed=4, n=5, frames=0, **USD)
    extras = {
        "label": np.arange(5, dtype=np.int32),
        "features.0": np.linspace(0, 1, 10, dtype=np.float32).reshape(5, 2),
        "mask": np.array([True, False, True, True, False]),
        "f16": np.arange(5, dtype=np.float16),
        "u16 big-endian": np.arange(5, dtype=">u2"),
    }
    asset = asset.replace(splats=asset.splats.replace(extras=extras))
    path = tmp_path / "extras.usda"
    a3.save(asset, path)
    assert_same_asset(a3.load(path), asset)


def test_half_option_writes_half_attributes_only(tmp_path: Path) -> None:
    asset = random_asset(seed=5, sh_degree=2, frames=3, name="asset5", **USD)
    path = tmp_path / "half.usdc"
    a3.save(asset, path, half=True)
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath("/asset5/Splats")
    for name in ("positions", "orientations", "scales", "opacities", "radiance:sphericalHarmonicsCoefficients"):
        assert not prim.GetAttribute(name).HasAuthoredValue(), name
        assert prim.GetAttribute(name + "h").HasAuthoredValue(), name
    got = a3.load(path)
    f16 = lambda a: np.asarray(a, np.float16).astype(np.float32)  # noqa: E731
    np.testing.assert_array_equal(got.splats.means, f16(asset.splats.means))
    np.testing.assert_array_equal(got.splats.sh, f16(asset.splats.sh))
    np.testing.assert_array_equal(got.motion.quats, f16(asset.motion.quats))
    assert usd.validate_file(path) == []


def test_half_refuses_values_beyond_half_range(tmp_path: Path) -> None:
    asset = random_asset(seed=6, frames=0, **USD)
    means = asset.splats.means.copy()
    means[2, 1] = 1e6
    asset = asset.replace(splats=asset.splats.replace(means=means))
    with pytest.raises(FormatError, match=r"row 2: property 'positionsh'.*largest half-precision"):
        a3.save(asset, tmp_path / "big.usda", half=True)
    assert not list(tmp_path.iterdir())


def test_colmap_frame_is_rotated_to_y_up(tmp_path: Path) -> None:
    from animus3d_io.transforms import convert_frame

    asset = random_asset(seed=7, sh_degree=3, frames=3, frame="RDF", provenance=PROVENANCE)
    path = tmp_path / "colmap.usda"
    a3.save(asset, path)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    got = a3.load(path)
    want = convert_frame(asset, "RUB")
    assert got.metadata.frame.code == "RUB"
    np.testing.assert_array_equal(got.splats.means, want.splats.means)
    np.testing.assert_array_equal(got.splats.sh, want.splats.sh)  # SH rotated, not relabelled
    assert not np.allclose(got.splats.sh[:, 1:], asset.splats.sh[:, 1:])


@pytest.mark.parametrize(
    ("frame", "up_axis", "stage_up", "read_frame"),
    [
        ("RFU", None, "Z", "RFU"),
        ("RUB", None, "Y", "RUB"),
        ("RUB", "Z", "Z", "RFU"),
        ("RFU", "Y", "Y", "RUB"),
    ],
)
def test_up_axis(tmp_path: Path, frame: str, up_axis, stage_up: str, read_frame: str) -> None:
    from animus3d_io.transforms import convert_frame

    asset = random_asset(seed=8, sh_degree=1, frames=2, frame=frame, provenance=PROVENANCE)
    path = tmp_path / "up.usdc"
    a3.save(asset, path, up_axis=up_axis)
    assert UsdGeom.GetStageUpAxis(Usd.Stage.Open(str(path))) == stage_up
    got = a3.load(path)
    assert got.metadata.frame.code == read_frame
    np.testing.assert_allclose(got.splats.means, convert_frame(asset, read_frame).splats.means, atol=1e-6)


def test_fallback_option_and_reader_ignores_fallback(tmp_path: Path) -> None:
    asset = random_asset(seed=9, frames=3, name="asset9", **USD)
    with_fb, without = tmp_path / "fb.usda", tmp_path / "nofb.usda"
    a3.save(asset, with_fb)
    a3.save(asset, without, fallback=False)
    stage_fb, stage_nofb = Usd.Stage.Open(str(with_fb)), Usd.Stage.Open(str(without))
    assert stage_fb.GetPrimAtPath("/asset9/FallbackPoints").IsA(UsdGeom.Points)
    assert not stage_nofb.GetPrimAtPath("/asset9/FallbackPoints")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # reading with a fallback present warns about nothing
        assert_same_asset(a3.load(with_fb), asset)


def test_points_alone_read_as_isotropic_splats_with_warning(tmp_path: Path) -> None:
    asset = random_asset(seed=10, frames=3, name="asset10", animate=("scales", "opacities"), **USD)
    path = tmp_path / "fb.usdc"
    a3.save(asset, path)
    stage = Usd.Stage.Open(str(path))
    stage.RemovePrim("/asset10/Splats")
    stage.Save()
    with pytest.warns(UserWarning, match="isotropic splats"):
        got = a3.load(path)
    n = asset.count
    np.testing.assert_allclose(got.splats.means, asset.splats.means, atol=1e-7)
    sigma = np.cbrt(asset.splats.scales.astype(np.float64).prod(axis=1))
    np.testing.assert_allclose(got.splats.scales, np.repeat(sigma[:, None], 3, axis=1), rtol=1e-6)
    np.testing.assert_array_equal(got.splats.quats, np.tile([1, 0, 0, 0], (n, 1)))
    assert got.motion.num_frames == 3
    np.testing.assert_allclose(got.motion.offsets, asset.motion.offsets, atol=offsets_tolerance(asset))
    np.testing.assert_array_equal(got.motion.opacities, asset.motion.opacities)
    np.testing.assert_allclose(got.motion.times, asset.motion.times, rtol=1e-12)


def _third_party_stage(path: Path, prims: int = 1, half: bool = False, xform: bool = False) -> np.ndarray:
    """A file shaped like other tools write: splat prims at the root, no default prim."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    rng = np.random.default_rng(1)
    means = rng.normal(size=(4, 3)).astype(np.float32)
    for i in range(prims):
        parent = f"/World{i}"
        xf = UsdGeom.Xform.Define(stage, parent)
        if xform:
            xf.AddTranslateOp().Set(Gf.Vec3d(1, 2, 3))
            xf.AddRotateZOp().Set(90.0)
            xf.AddScaleOp().Set(Gf.Vec3f(2, 2, 2))
        gs = UsdVol.ParticleField3DGaussianSplat.Define(stage, f"{parent}/Gauss")
        m = means + i
        if half:
            gs.CreatePositionshAttr().Set(Vt.Vec3hArray.FromNumpy(m.astype(np.float16)))
            gs.CreateScaleshAttr().Set(Vt.Vec3hArray.FromNumpy(np.full((4, 3), 0.5, np.float16)))
            gs.CreateOrientationshAttr().Set(Vt.QuathArray.FromNumpy(np.tile(np.float16([0, 0, 0, 1]), (4, 1))))
            gs.CreateOpacitieshAttr().Set(Vt.HalfArray.FromNumpy(np.full(4, 0.5, np.float16)))
            gs.CreateRadianceSphericalHarmonicsDegreeAttr().Set(0)
            gs.CreateRadianceSphericalHarmonicsCoefficientshAttr().Set(
                Vt.Vec3hArray.FromNumpy(np.zeros((4, 3), np.float16))
            )
        else:
            gs.CreatePositionsAttr().Set(Vt.Vec3fArray.FromNumpy(m))
            gs.CreateRadianceSphericalHarmonicsDegreeAttr().Set(0)
            gs.CreateRadianceSphericalHarmonicsCoefficientsAttr().Set(
                Vt.Vec3fArray.FromNumpy(np.zeros((4, 3), np.float32))
            )
    stage.Save()
    return means


def test_root_prim_without_default_prim_and_half_only(tmp_path: Path) -> None:
    path = tmp_path / "other.usda"
    means = _third_party_stage(path, half=True)
    got = a3.load(path)
    np.testing.assert_array_equal(got.splats.means, means.astype(np.float16).astype(np.float32))
    np.testing.assert_array_equal(got.splats.scales, np.full((4, 3), 0.5, np.float32))
    assert got.metadata.frame.code == "RFU"
    assert got.motion is None


def test_several_splat_prims_choose_by_path_and_info_lists_them(tmp_path: Path) -> None:
    path = tmp_path / "many.usda"
    means = _third_party_stage(path, prims=3)
    with pytest.warns(UserWarning, match="3 splat prims"):
        first = a3.load(path)
    np.testing.assert_array_equal(first.splats.means, means)
    second = a3.load(path, prim_path="/World2/Gauss")
    np.testing.assert_array_equal(second.splats.means, means + 2)
    info = usd.describe(path)
    listed = " ".join(v for k, v in info.items() if k.startswith("usd splat prim"))
    assert all(f"/World{i}/Gauss: N=4" in listed for i in range(3))
    with pytest.raises(FormatError, match=r"element '/Nope'.*splat prims: \['/World0/Gauss'"):
        a3.load(path, prim_path="/Nope")


def test_parent_xform_ignored_with_warning_or_baked(tmp_path: Path) -> None:
    path = tmp_path / "xf.usda"
    means = _third_party_stage(path, xform=True)
    with pytest.warns(UserWarning, match="bake_xform=True"):
        plain = a3.load(path)
    np.testing.assert_array_equal(plain.splats.means, means)
    baked = a3.load(path, bake_xform=True)
    rot = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], np.float64)
    want = (2 * means.astype(np.float64)) @ rot.T + [1, 2, 3]
    np.testing.assert_allclose(baked.splats.means, want, atol=1e-5)
    np.testing.assert_allclose(baked.splats.scales, 2.0, atol=1e-6)


def _broken(path: Path, mutate) -> Path:
    asset = random_asset(seed=11, n=5, sh_degree=1, frames=3, name="asset11", **USD)
    a3.save(asset, path, fallback=False)
    stage = Usd.Stage.Open(str(path))
    mutate(stage.GetPrimAtPath("/asset11/Splats"))
    stage.Save()
    return path


REFUSALS = [
    (
        "short sample",
        lambda p: p.GetAttribute("scales").Set(Vt.Vec3fArray(4), Usd.TimeCode(1)),
        r"element '/asset11/Splats': property 'scales': value 4: at time code 1.0: 4 entries, but positions holds N=5",
    ),
    (
        "positions sample",
        lambda p: p.GetAttribute("positions").Set(Vt.Vec3fArray(6), Usd.TimeCode(2)),
        r"property 'positions': value 6: at time code 2.0: 6 entries",
    ),
    (
        "sh length",
        lambda p: p.GetAttribute("radiance:sphericalHarmonicsCoefficients").Set(Vt.Vec3fArray(5)),
        r"property 'radiance:sphericalHarmonicsCoefficients': value 5: SH array holds 5 coefficients; "
        r"N·\(d\+1\)² = 5·4 = 20",
    ),
    (
        "sh degree sampled",
        lambda p: p.GetAttribute("radiance:sphericalHarmonicsDegree").Set(1, Usd.TimeCode(0)),
        r"property 'radiance:sphericalHarmonicsDegree'.*uniform but has 1 time samples",
    ),
    (
        "sh degree 7",
        lambda p: p.GetAttribute("radiance:sphericalHarmonicsDegree").Set(7),
        r"value 7: SH degree must be 0, 1, 2 or 3",
    ),
    ("no positions", lambda p: p.RemoveProperty("positions"), r"has no positions"),
]


@pytest.mark.parametrize(("case", "mutate", "message"), REFUSALS, ids=[r[0] for r in REFUSALS])
def test_refusals_are_located(tmp_path: Path, case: str, mutate, message: str) -> None:
    path = _broken(tmp_path / "broken.usda", mutate)
    with pytest.raises(FormatError, match=message) as info:
        a3.load(path)
    assert str(path) in str(info.value)


def test_unreadable_file_is_a_format_error(tmp_path: Path) -> None:
    path = tmp_path / "junk.usda"
    path.write_text("#usda 1.0\n(\n  this is not usd\n")
    with pytest.raises(FormatError, match="USD cannot open the file"):
        a3.load(path)


def test_no_splat_prim(tmp_path: Path) -> None:
    path = tmp_path / "empty.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/A")
    stage.Save()
    with pytest.raises(FormatError, match="no ParticleField3DGaussianSplat prim"):
        a3.load(path)


def test_usdz_package_rules_by_reading_headers(tmp_path: Path) -> None:
    from animus3d_io.formats.usd.usdz import ALIGNMENT, local_entries, package_problems

    asset = random_asset(seed=12, n=33, sh_degree=3, frames=2, **USD)
    path = tmp_path / "pkg.usdz"
    a3.save(asset, path)
    data = path.read_bytes()
    entries = local_entries(data, str(path))
    assert entries and entries[0][0].endswith(".usdc")
    assert all(offset % ALIGNMENT == 0 and method == 0 for _, offset, _, method in entries)
    assert package_problems(path) == []


def test_motion_field_embedded_bit_for_bit(tmp_path: Path) -> None:
    field = pytest.importorskip("animus3d_io.field")
    cfg = field.MotionFieldConfig(
        grid=field.GridConfig(resolution=(4, 4, 4, 3), multires=(1,), features=4),
        mlp=field.MLPConfig(trunk_width=8, head_width=8),
        frames=3,
    )
    f = field.MotionField.initial(cfg, seed=3)
    arrays = {
        k: (v + np.float32(1e-3) * np.arange(v.size, dtype=np.float32).reshape(v.shape)) for k, v in f.arrays.items()
    }
    f = field.MotionField(cfg, arrays)
    base = random_asset(seed=13, n=6, frames=0, name="asset13", **USD)
    asset = base.replace(motion=field.FieldDrivenMotion(f), metadata=base.metadata.replace(fps=None))
    for suffix in (".usda", ".usdc", ".usdz"):
        path = tmp_path / f"field{suffix}"
        a3.save(asset, path)
        got = a3.load(path)
        assert got.motion.kind == "field"
        assert got.motion.field.equals(f)
        for name, value in f.arrays.items():
            assert got.motion.field.arrays[name].tobytes() == value.tobytes(), name
        np.testing.assert_allclose(
            got.baked_motion().offsets, asset.baked_motion().offsets, atol=offsets_tolerance(asset)
        )
        stage = Usd.Stage.Open(str(path))
        prim = stage.GetPrimAtPath("/asset13/Splats")
        assert "Animus3DMotionFieldAPI" in prim.GetMetadata("apiSchemas").GetAddedOrExplicitItems()
        assert usd.validate_file(path) == []


def test_field_through_frame_change_keeps_the_field(tmp_path: Path) -> None:
    field = pytest.importorskip("animus3d_io.field")
    cfg = field.MotionFieldConfig(
        grid=field.GridConfig(resolution=(3, 3, 3, 2), multires=(1,), features=2),
        mlp=field.MLPConfig(trunk_width=4, head_width=4),
        frames=2,
    )
    f = field.MotionField.initial(cfg, seed=4)
    base = random_asset(seed=14, n=4, frames=0, frame="RDF", provenance=PROVENANCE)
    asset = base.replace(motion=field.FieldDrivenMotion(f))
    path = tmp_path / "rdf_field.usda"
    a3.save(asset, path)
    got = a3.load(path)
    assert got.metadata.frame.code == "RUB"
    assert got.motion.inner.field.equals(f)
    np.testing.assert_allclose(got.motion.sim.rotation, np.diag([1.0, -1.0, -1.0]))


_WITHOUT_PLUGIN = """
import sys
from pxr import Usd, UsdVol
UsdVol.ParticleField3DGaussianSplat.Define(Usd.Stage.CreateInMemory(), "/S")  # builds USD's schema registry,
# so our plugin cannot register any more
import numpy as np
import animus3d_io as a3
from animus3d_io.formats import usd
assert not usd.SCHEMA_REGISTERED
got = a3.load(sys.argv[1])
print(got.motion.kind, sum(v.size for v in got.motion.field.arrays.values()))
"""


def test_field_reads_without_the_schema_plugin(tmp_path: Path) -> None:
    field = pytest.importorskip("animus3d_io.field")
    cfg = field.MotionFieldConfig(
        grid=field.GridConfig(resolution=(3, 3, 3, 2), multires=(1,), features=2),
        mlp=field.MLPConfig(trunk_width=4, head_width=4),
        frames=2,
    )
    f = field.MotionField.initial(cfg, seed=5)
    base = random_asset(seed=15, n=4, frames=0, **USD)
    path = tmp_path / "f.usdc"
    a3.save(base.replace(motion=field.FieldDrivenMotion(f)), path)
    out = subprocess.run([sys.executable, "-c", _WITHOUT_PLUGIN, str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["field", str(sum(v.size for v in f.arrays.values()))]


def test_schema_plugin_registers_when_we_load_usd_first() -> None:
    code = (
        "import animus3d_io.formats.usd as u; from pxr import Usd; "
        "d = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('Animus3DMotionFieldAPI'); "
        "print(u.SCHEMA_REGISTERED, sorted(d.GetPropertyNames()))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.startswith("True ['animus3d:motionField:arrayNames', 'animus3d:motionField:config'")


def test_import_animus3d_io_does_not_import_pxr() -> None:
    code = "import sys, animus3d_io; print('pxr' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_static_asset_metadata_and_empty_asset(tmp_path: Path) -> None:
    asset = random_asset(seed=16, n=0, frames=0, **USD)
    asset = asset.replace(
        metadata=Metadata(name="empty one", meters_per_unit=0.01, color_space="lin_rec709_display", frame="RFU")
    )
    path = tmp_path / "empty.usdc"
    a3.save(asset, path, validate=False)  # animus3d_io.validate cannot check N = 0 yet (reported)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01
    assert stage.GetDefaultPrim().GetName() == "empty_one"
    assert_same_asset(a3.load(path), asset)


def test_unknown_option_is_refused(tmp_path: Path) -> None:
    # Adapted (issue 11): the message now comes from the shared option parser ("unknown USD writer
    # option(s) [...]; valid USD writer options: ..."); the error is still a TypeError (an OptionError).
    with pytest.raises(TypeError, match=r"unknown USD writer option\(s\) \['halfs'\].*valid USD writer options: half"):
        a3.save(random_asset(frames=0, **USD), tmp_path / "x.usda", halfs=True)


def test_baked_motion_without_attribute_changes(tmp_path: Path) -> None:
    asset = random_asset(seed=17, n=3, frames=2, animate=(), **USD)
    asset = asset.replace(motion=BakedMotion(times=asset.motion.times, offsets=np.zeros((2, 3, 3))))
    path = tmp_path / "still.usda"
    a3.save(asset, path)
    assert_same_asset(a3.load(path), asset)


strategies = pytest.importorskip("tests.strategies")


@settings(max_examples=15, deadline=None)
@given(asset=strategies.assets(max_n=8, max_frames=3), suffix=st.sampled_from([".usda", ".usdc", ".usdz"]))
def test_round_trip_shared_strategy(tmp_path_factory, asset: SplatAsset, suffix: str) -> None:
    from animus3d_io.transforms import convert_frame

    path = tmp_path_factory.mktemp("s") / f"a{suffix}"
    a3.save(asset, path)
    want = convert_frame(asset, "RUB") if asset.metadata.frame.code == "RDF" else asset
    assert_same_asset(a3.load(path), want)
