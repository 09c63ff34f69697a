"""The splat-aware USD validator: each class of broken file, built by hand with pxr, is caught
(and USD's generic validators catch none of them); files we write give zero errors from both."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

import animus3d_io as a3

from .strategies import PROVENANCE, random_asset

pxr = pytest.importorskip("pxr")
from pxr import Gf, Usd, UsdGeom, UsdVol, Vt  # noqa: E402

usd = pytest.importorskip("animus3d_io.formats.usd")
from animus3d_io.formats.usd.validator import splat_problems, usd_validation_problems  # noqa: E402

N = 4


def _good_stage(path: Path) -> Usd.Stage:
    """A valid, animated splat stage written with plain pxr (2 time samples)."""
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Root").GetPrim()
    stage.SetDefaultPrim(root)
    gs = UsdVol.ParticleField3DGaussianSplat.Define(stage, "/Root/Splats")
    pos = np.arange(N * 3, dtype=np.float32).reshape(N, 3)
    gs.CreatePositionsAttr().Set(Vt.Vec3fArray.FromNumpy(pos))
    gs.CreateOrientationsAttr().Set(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)] * N))
    gs.CreateScalesAttr().Set(Vt.Vec3fArray.FromNumpy(np.full((N, 3), 0.1, np.float32)))
    gs.CreateOpacitiesAttr().Set(Vt.FloatArray([0.5] * N))
    gs.CreateRadianceSphericalHarmonicsDegreeAttr().Set(1)
    gs.CreateRadianceSphericalHarmonicsCoefficientsAttr().Set(Vt.Vec3fArray(N * 4))
    extent = gs.CreateExtentAttr()
    extent.Set(Vt.Vec3fArray([Gf.Vec3f(-1, -1, -1), Gf.Vec3f(12, 12, 12)]))
    for t in (0.0, 1.0):
        gs.GetPositionsAttr().Set(Vt.Vec3fArray.FromNumpy(pos + t), t)
        extent.Set(Vt.Vec3fArray([Gf.Vec3f(-1, -1, -1), Gf.Vec3f(13, 13, 13)]), t)
    return stage


def _set(name: str, value, time=None):
    def mutate(prim: Usd.Prim) -> None:
        attr = prim.GetAttribute(name)
        if time is None:
            attr.Set(value)
        else:
            attr.Set(value, time)

    return mutate


BROKEN = [
    (
        "count at a time sample",
        _set("positions", Vt.Vec3fArray(N - 1), 1.0),
        "Splats.positions",
        "t=1",
        "3 entries, but N=4",
    ),
    (
        "count of orientations",
        _set("orientations", Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)] * (N + 2))),
        "Splats.orientations",
        "default",
        "6 entries, but N=4",
    ),
    ("count of a sampled scale", _set("scales", Vt.Vec3fArray(2), 0.0), "Splats.scales", "t=0", "2 entries"),
    (
        "SH length",
        _set("radiance:sphericalHarmonicsCoefficients", Vt.Vec3fArray(5)),
        "Splats.radiance:sphericalHarmonicsCoefficients",
        "default",
        "5 coefficients, but N·(d+1)² = 4·4 = 16",
    ),
    (
        "SH degree out of range",
        _set("radiance:sphericalHarmonicsDegree", 5),
        "Splats.radiance:sphericalHarmonicsDegree",
        None,
        "SH degree must be 0, 1, 2 or 3",
    ),
    (
        "zero quaternion",
        _set("orientations", Vt.QuatfArray([Gf.Quatf(0, 0, 0, 0)] + [Gf.Quatf(1, 0, 0, 0)] * 3)),
        "Splats.orientations",
        ("default", 0),
        "zero quaternion",
    ),
    (
        "non-unit quaternion",
        _set("orientations", Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)] * 3 + [Gf.Quatf(2, 0, 0, 0)])),
        "Splats.orientations",
        ("default", 3),
        "not a unit quaternion",
    ),
    (
        "negative sigma",
        _set("scales", Vt.Vec3fArray([Gf.Vec3f(0.1, -0.2, 0.1)] * N)),
        "Splats.scales",
        ("default", 0),
        "σ must be ≥ 0",
    ),
    (
        "opacity above one",
        _set("opacities", Vt.FloatArray([0.5, 5.0, 0.5, 0.5])),
        "Splats.opacities",
        ("default", 1),
        "α must be in [0, 1]",
    ),
    (
        "opacity below zero at a sample",
        _set("opacities", Vt.FloatArray([0.5, 0.5, -0.1, 0.5]), 1.0),
        "Splats.opacities",
        ("t=1", 2),
        "α must be in [0, 1]",
    ),
    (
        "NaN position",
        _set("positions", Vt.Vec3fArray([Gf.Vec3f(float("nan"), 0, 0)] * N)),
        "Splats.positions",
        ("default", 0),
        "not finite",
    ),
    ("missing extent", lambda p: p.RemoveProperty("extent"), "Splats.extent", None, "missing"),
    (
        "extent too small at a sample",
        _set("extent", Vt.Vec3fArray([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 1, 1)]), 1.0),
        "Splats.extent",
        "t=1",
        "too small: does not contain the splat centres",
    ),
    (
        "extent not time-sampled",
        lambda p: p.GetAttribute("extent").ClearAtTime(0.0) and p.GetAttribute("extent").ClearAtTime(1.0),
        "Splats.extent",
        None,
        "not; author it per sample",
    ),
    (
        "time-sampled SH degree",
        _set("radiance:sphericalHarmonicsDegree", 1, 0.0),
        "Splats.radiance:sphericalHarmonicsDegree",
        None,
        "uniform attribute has 1 time samples",
    ),
    (
        "time-sampled sorting hint",
        lambda p: UsdVol.ParticleField3DGaussianSplat(p).CreateSortingModeHintAttr().Set("zDepth", 3.0),
        "Splats.sortingModeHint",
        None,
        "uniform attribute has 1 time samples",
    ),
]


@pytest.mark.parametrize(("case", "mutate", "attribute", "index", "message"), BROKEN, ids=[b[0] for b in BROKEN])
def test_each_broken_class_is_caught_and_generic_validators_miss_it(
    tmp_path: Path, case, mutate, attribute, index, message
) -> None:
    path = tmp_path / "broken.usda"
    stage = _good_stage(path)
    assert splat_problems(stage) == []
    mutate(stage.GetPrimAtPath("/Root/Splats"))
    stage.Save()
    problems = [p for p in usd.validate_file(path) if p.severity == "error"]
    hits = [p for p in problems if p.attribute.endswith(attribute) and message in p.message]
    assert hits, f"{case}: not caught; got {[str(p) for p in problems]}"
    assert hits[0].index == index
    generic = [p for p in usd_validation_problems(Usd.Stage.Open(str(path))) if p.severity == "error"]
    assert generic == [], f"the generic validators now catch {case!r}: {generic}"


def test_extent_without_radii_is_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "tight.usda"
    stage = _good_stage(path)
    prim = stage.GetPrimAtPath("/Root/Splats")
    prim.GetAttribute("extent").Set(Vt.Vec3fArray([Gf.Vec3f(0, 1, 2), Gf.Vec3f(9, 10, 11)]))
    stage.Save()
    problems = usd.validate_file(path)
    assert [p.severity for p in problems] == ["warning"]
    assert "3σ ellipsoids" in problems[0].message and problems[0].index == "default"


def test_points_count_over_time(tmp_path: Path) -> None:
    path = tmp_path / "pts.usda"
    stage = _good_stage(path)
    pts = UsdGeom.Points.Define(stage, "/Root/Fallback")
    pts.CreatePointsAttr().Set(Vt.Vec3fArray(N))
    pts.GetPointsAttr().Set(Vt.Vec3fArray(N + 1), 2.0)
    stage.Save()
    assert [str(p) for p in usd.validate_file(path, generic=False)] == [
        "error: /Root/Fallback.points[t=2]: value 5: 5 points, but 4 at the default time; USD holds instead of "
        "interpolating"
    ]


def test_generic_validators_do_run(tmp_path: Path) -> None:
    path = tmp_path / "nometa.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdVol.ParticleField3DGaussianSplat.Define(stage, "/S").CreatePositionsAttr().Set(Vt.Vec3fArray(0))
    stage.Save()
    names = {p.attribute for p in usd.validate_file(path)}
    assert {
        "usd:usdGeomValidators:StageMetadataChecker.MissingUpAxisMetadata",
        "usd:usdValidation:StageMetadataChecker.MissingDefaultPrim",
    } <= names


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usdz"])
@pytest.mark.parametrize("half", [False, True])
def test_our_files_are_clean(tmp_path: Path, suffix: str, half: bool) -> None:
    asset = random_asset(seed=31, n=20, sh_degree=3, frames=3, frame="RDF", provenance=PROVENANCE)
    path = tmp_path / f"ours{suffix}"
    a3.save(asset, path, half=half)
    assert usd.validate_file(path) == []


def _zip(path: Path, layer: Path, compress: bool = False, pad: bool = False) -> None:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED) as zf:
        if pad:
            zf.writestr("readme.txt", "x")  # a non-layer first, at an arbitrary offset
        zf.write(layer, "x.usdc")


@pytest.mark.parametrize(
    ("case", "compress", "pad", "message"),
    [
        ("unaligned", False, False, "not a multiple of 64"),
        ("compressed", True, False, "compressed entry"),
        ("first file not a layer", False, True, "first file of a usdz package must be a USD layer"),
    ],
)
def test_usdz_packaging_rules(tmp_path: Path, case, compress, pad, message) -> None:
    layer = tmp_path / "x.usdc"
    a3.save(random_asset(seed=32, n=5, frame="RUB", provenance=PROVENANCE), layer)
    path = tmp_path / "bad.usdz"
    _zip(path, layer, compress, pad)
    problems = usd.validate_file(path, generic=False)
    assert any(message in p.message for p in problems), [str(p) for p in problems]


def test_truncated_usdz_header_is_reported_not_trusted(tmp_path: Path) -> None:
    layer = tmp_path / "x.usdc"
    a3.save(random_asset(seed=33, n=5, frame="RUB", provenance=PROVENANCE), layer)
    good = tmp_path / "good.usdz"
    a3.save(random_asset(seed=33, n=5, frame="RUB", provenance=PROVENANCE), good)
    data = good.read_bytes()
    bad = tmp_path / "cut.usdz"
    bad.write_bytes(data[: len(data) // 2])
    problems = usd.validate_file(bad, generic=False)
    assert any("runs past the end of the file" in p.message for p in problems)
