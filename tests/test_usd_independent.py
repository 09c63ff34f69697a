"""Open our USD files with plain ``pxr`` (not our reader) and compare with the asset."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import animus3d_io as a3
from animus3d_io.activations import SH_C0

from .strategies import PROVENANCE, random_asset

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom, UsdVol  # noqa: E402


def _quats(value) -> np.ndarray:
    """A VtQuatfArray as [N, 4] w, x, y, z, through Gf accessors (not our numpy view)."""
    return np.array([[q.GetReal(), *q.GetImaginary()] for q in value], np.float32)


@pytest.fixture(params=[".usda", ".usdc", ".usdz"])
def written(request, tmp_path: Path):
    asset = random_asset(seed=21, n=7, sh_degree=2, frames=4, frame="RUB", provenance=PROVENANCE)
    path = tmp_path / f"walk{request.param}"
    a3.save(asset, path)
    stage = Usd.Stage.Open(str(path))
    return asset, stage


def test_default_values_are_the_canonical_splats(written) -> None:
    asset, stage = written
    prim = stage.GetDefaultPrim()
    gs = UsdVol.ParticleField3DGaussianSplat(prim.GetChild("Splats"))
    assert gs
    s = asset.splats
    np.testing.assert_array_equal(np.array(gs.GetPositionsAttr().Get(), np.float32), s.means)
    np.testing.assert_array_equal(_quats(gs.GetOrientationsAttr().Get()), s.quats)
    np.testing.assert_array_equal(np.array(gs.GetScalesAttr().Get(), np.float32), s.scales)
    np.testing.assert_array_equal(np.array(gs.GetOpacitiesAttr().Get(), np.float32), s.opacities)
    sh = np.array(gs.GetRadianceSphericalHarmonicsCoefficientsAttr().Get(), np.float32)
    np.testing.assert_array_equal(sh, s.sh.reshape(-1, 3))  # grouped per splat, INRIA order
    assert gs.GetRadianceSphericalHarmonicsDegreeAttr().Get() == 2
    assert gs.GetRadianceSphericalHarmonicsDegreeAttr().GetNumTimeSamples() == 0
    assert gs.GetProjectionModeHintAttr().Get() == "perspective"
    assert gs.GetSortingModeHintAttr().Get() == "zDepth"


def test_time_samples_and_stage_timing(written) -> None:
    asset, stage = written
    gs = UsdVol.ParticleField3DGaussianSplat(stage.GetDefaultPrim().GetChild("Splats"))
    motion, fps = asset.motion, asset.metadata.fps
    codes = list(motion.times * fps)
    assert stage.GetTimeCodesPerSecond() == fps
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (codes[0], codes[-1])
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    for attr in (
        gs.GetPositionsAttr(),
        gs.GetOrientationsAttr(),
        gs.GetScalesAttr(),
        gs.GetOpacitiesAttr(),
        gs.GetExtentAttr(),
    ):
        assert list(attr.GetTimeSamples()) == codes, attr.GetName()
    assert gs.GetRadianceSphericalHarmonicsCoefficientsAttr().GetNumTimeSamples() == 0
    for k, code in enumerate(codes):
        frame = motion.frame_splats(k, asset.splats)
        np.testing.assert_array_equal(np.array(gs.GetPositionsAttr().Get(code), np.float32), frame.means)
        np.testing.assert_array_equal(_quats(gs.GetOrientationsAttr().Get(code)), frame.quats)
        np.testing.assert_array_equal(np.array(gs.GetScalesAttr().Get(code), np.float32), frame.scales)
        np.testing.assert_array_equal(np.array(gs.GetOpacitiesAttr().Get(code), np.float32), frame.opacities)


def test_mid_frame_interpolation_matches_baked_motion_sample(written) -> None:
    asset, stage = written
    gs = UsdVol.ParticleField3DGaussianSplat(stage.GetDefaultPrim().GetChild("Splats"))
    fps = asset.metadata.fps
    for k in range(asset.motion.num_frames - 1):
        t = 0.5 * (asset.motion.times[k] + asset.motion.times[k + 1])
        want = asset.motion.sample(t, asset.splats)
        code = t * fps
        np.testing.assert_allclose(np.array(gs.GetPositionsAttr().Get(code)), want.means, atol=1e-5)
        np.testing.assert_allclose(np.array(gs.GetScalesAttr().Get(code)), want.scales, atol=1e-6)
        np.testing.assert_allclose(np.array(gs.GetOpacitiesAttr().Get(code)), want.opacities, atol=1e-6)
        got_q = _quats(gs.GetOrientationsAttr().Get(code)).astype(np.float64)
        dots = np.abs(np.sum(got_q * want.quats, axis=1))  # q and −q are one rotation
        np.testing.assert_allclose(dots, 1.0, atol=1e-5)


def test_extent_bounds_every_3_sigma_ellipsoid_at_every_sample(written) -> None:
    asset, stage = written
    prim = stage.GetDefaultPrim().GetChild("Splats")
    cache = UsdGeom.BBoxCache(Usd.TimeCode.Default(), [UsdGeom.Tokens.default_])
    for k, code in enumerate([None, *list(asset.motion.times * asset.metadata.fps)]):
        splats = asset.splats if code is None else asset.motion.frame_splats(k - 1, asset.splats)
        cache.SetTime(Usd.TimeCode.Default() if code is None else Usd.TimeCode(code))
        box = cache.ComputeLocalBound(prim).ComputeAlignedRange()
        assert not box.IsEmpty()
        lo, hi = np.array(box.GetMin()), np.array(box.GetMax())
        # sample points on each 3σ ellipsoid's principal axes: all inside the box
        from animus3d_io.quaternions import quat_to_matrix

        rot = quat_to_matrix(splats.quats)
        for axis in range(3):
            for sign in (-1, 1):
                tip = splats.means + sign * 3 * rot[:, :, axis] * splats.scales[:, axis : axis + 1]
                assert (tip >= lo - 1e-5).all() and (tip <= hi + 1e-5).all()


def test_fallback_points_follow_the_splats(written) -> None:
    asset, stage = written
    pts = UsdGeom.Points(stage.GetDefaultPrim().GetChild("FallbackPoints"))
    gs = UsdVol.ParticleField3DGaussianSplat(stage.GetDefaultPrim().GetChild("Splats"))
    assert list(pts.GetPointsAttr().GetTimeSamples()) == list(gs.GetPositionsAttr().GetTimeSamples())
    for code in gs.GetPositionsAttr().GetTimeSamples():
        got, want = pts.GetPointsAttr().Get(code), gs.GetPositionsAttr().Get(code)
        np.testing.assert_array_equal(np.array(got), np.array(want))
    srgb = np.clip(0.5 + SH_C0 * asset.splats.sh[:, 0].astype(np.float64), 0, 1)
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(np.array(pts.GetDisplayColorAttr().Get()), linear, atol=1e-6)
    np.testing.assert_allclose(np.array(pts.GetDisplayOpacityAttr().Get()), asset.splats.opacities)
    assert pts.GetWidthsInterpolation() == UsdGeom.Tokens.vertex
    geo_mean = np.cbrt(asset.splats.scales.astype(np.float64).prod(axis=1))
    np.testing.assert_allclose(np.array(pts.GetWidthsAttr().Get()), 2 * geo_mean, rtol=1e-6)


def test_metadata_and_provenance_in_custom_data(written) -> None:
    asset, stage = written
    import json

    info = stage.GetDefaultPrim().GetChild("Splats").GetCustomDataByKey("animus3d")
    assert json.loads(info["metadata"]) == asset.metadata.to_json()
    assert info["frame"] == "RUB"
    assert UsdGeom.GetStageMetersPerUnit(stage) == asset.metadata.meters_per_unit
