"""A motion field seen through frame changes (issue 11: the asset's motion has no single owner).

The field is authoritative and never altered by a frame change: ``convert_frame`` wraps it in a
:class:`~animus3d_io.transforms.TransformedMotion`. These tests hold that wrapper to the field's own
evaluation, frame-converted *afterwards* as a static asset would be:

- time range and ``splats_at(t)`` at non-keyframe times are the field's, not interpolated frames;
- the field is always fed exactly the canonical splats it was made for, quaternion sign included
  (the field adds Δq to q before normalising, so −q + Δq is a different rotation);
- baked, sampled and saved-then-loaded rotations equal the field's rotations, frame-converted.

Rotations are compared as matrices wherever the quaternion sign is legitimately free.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

import animus3d_io
from animus3d_io import Metadata, SplatAsset, Splats
from animus3d_io.field import FieldDrivenMotion, bake, evaluate_many, field_view, rebake
from animus3d_io.motion import Motion
from animus3d_io.quaternions import quat_to_matrix
from animus3d_io.transforms import TransformedMotion, convert_frame, transform_asset
from tests.strategies import all_frame_codes, random_splats

from .test_motion_field import IN_TINY_BOUNDS, random_field, tiny_config

field_motion_module = importlib.import_module("animus3d_io.field.motion")  # where the field meets the asset


ALL_FRAMES = all_frame_codes()
CHAINS = [
    ("RUB",),
    ("FLU",),
    ("RUB", "FLU"),  # RDF → RUB → FLU: a 180° turn, then a 120° one
    ("RUB", "FLU", "RDF"),  # back home: the wrapper unwraps
    ("LUF", "RFU", "BDL", "FLU"),  # mirrors and proper turns mixed
    ("RUB", "RDF", "RUB"),
]
TIMES = np.array([0.61, 0.97, 1.37, 2.03])
"""Seconds inside the field's (0.5, 2.5) range and on none of its baked frames."""


def _field_asset(seed: int = 0, n: int = 24, frame: str = "RDF", fps: float | None = 4.0) -> SplatAsset:
    """An asset whose random field moves every splat: Δx, Δq, Δs and Δo are all non-zero."""
    field = random_field(tiny_config(), seed=seed, scale=0.5)
    splats = random_splats(seed, n, **IN_TINY_BOUNDS)
    asset = SplatAsset(splats, FieldDrivenMotion(field), Metadata(name="walk", fps=fps, frame=frame))
    dq = evaluate_many(field, asset.splats.means, TIMES).dquats
    assert np.abs(dq).max() > 0.05  # the test is only meaningful when the field really turns splats
    return asset


def _chain(asset: SplatAsset, codes: tuple[str, ...]) -> SplatAsset:
    for code in codes:
        asset = convert_frame(asset, code)
    return asset


def _converted(splats: Splats, source: str, target: str) -> Splats:
    """``splats`` (a static asset in ``source``) expressed in ``target``: the reference conversion."""
    return convert_frame(SplatAsset(splats, None, Metadata(frame=source)), target).splats


def _rotations(quats: np.ndarray) -> np.ndarray:
    return quat_to_matrix(quats)


def _assert_same_splats(got: Splats, want: Splats, atol: float = 2e-5, what: str = "") -> None:
    np.testing.assert_allclose(got.means, want.means, atol=atol, err_msg=f"{what} means")
    np.testing.assert_allclose(_rotations(got.quats), _rotations(want.quats), atol=atol, err_msg=f"{what} rotations")
    np.testing.assert_allclose(got.scales, want.scales, rtol=atol, err_msg=f"{what} scales")
    np.testing.assert_allclose(got.opacities, want.opacities, atol=atol, err_msg=f"{what} opacities")
    np.testing.assert_array_equal(got.sh, want.sh, err_msg=f"{what} SH")


class _Spy:
    """Records the canonical splats every bake or evaluation of the field is given."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch):
        self.seen: list[Splats] = []
        real_bake, real_apply = field_motion_module.bake_field, field_motion_module.apply_offsets

        def bake_field(field, canonical, times, *args, **kwargs):
            self.seen.append(canonical)
            return real_bake(field, canonical, times, *args, **kwargs)

        def apply_offsets(canonical, offsets):
            self.seen.append(canonical)
            return real_apply(canonical, offsets)

        monkeypatch.setattr(field_motion_module, "bake_field", bake_field)
        monkeypatch.setattr(field_motion_module, "apply_offsets", apply_offsets)

    def assert_all_exactly(self, canonical: Splats) -> None:
        assert self.seen, "the field was never evaluated"
        for got in self.seen:
            for name in ("quats", "means", "scales", "opacities"):
                np.testing.assert_array_equal(getattr(got, name), getattr(canonical, name), err_msg=name)
        self.seen.clear()


# ------------------------------------------------------------------------------------ bug 1
@pytest.mark.parametrize("chain", CHAINS, ids="-".join)
def test_splats_at_evaluates_the_field_before_and_after_every_frame_change(chain):
    asset = _field_asset(seed=1)
    field_motion = asset.motion
    for t in TIMES:  # before any change: the field itself
        _assert_same_splats(asset.splats_at(t), field_motion.sample(t, asset.splats), what=f"RDF t={t}")
    seen = ["RDF"]
    current = asset
    for code in chain:
        current = convert_frame(current, code)
        seen.append(code)
        assert current.time_range == field_motion.field.time_range, seen
        assert current.motion.time_range == field_motion.field.time_range, seen
        for t in TIMES:
            want = _converted(field_motion.sample(t, asset.splats), "RDF", code)
            _assert_same_splats(current.splats_at(t), want, what=f"{'->'.join(seen)} t={t}")


def test_splats_at_is_not_an_interpolation_of_baked_frames():
    """The measured symptom: 1.37 units off on a motion of amplitude 3.6 (here: any visible gap)."""
    asset = _field_asset(seed=2)
    rub = convert_frame(asset, "RUB")
    t = 1.37
    interpolated = rub.baked_motion().sample(t, rub.splats)
    exact = _converted(asset.motion.sample(t, asset.splats), "RDF", "RUB")
    assert np.abs(interpolated.means - exact.means).max() > 1e-3  # the frames really are coarse
    np.testing.assert_allclose(rub.splats_at(t).means, exact.means, atol=2e-5)


def test_wrapper_forwards_what_the_field_motion_offers():
    asset = _field_asset(seed=3)
    rub = convert_frame(asset, "RUB")
    motion = rub.motion
    assert isinstance(motion, TransformedMotion)
    assert isinstance(motion, Motion)
    assert motion.kind == "field" and field_view(motion).motion.authoritative == "field"
    assert motion.changing == asset.motion.changing == ("means", "quats", "scales", "opacities")
    assert motion.nbytes == asset.motion.nbytes
    assert motion.time_range == asset.motion.time_range
    assert animus3d_io.validate(rub) == []
    cached = rebake(rub, fps=4.0)
    assert isinstance(cached.motion, TransformedMotion)  # rebake keeps the frame change around the field
    assert field_view(cached.motion).cache_problems(cached.splats) == []


def test_every_motion_kind_offers_the_whole_protocol():
    """Baked frames, a field, and both behind a frame change: every member of ``Motion`` answers."""
    asset = _field_asset(seed=5)
    baked_asset = asset.replace(motion=asset.motion.to_baked(asset.splats, TIMES))
    for a in (asset, baked_asset, convert_frame(asset, "RUB"), convert_frame(baked_asset, "FLU")):
        m = a.motion
        assert isinstance(m, Motion), type(m)
        assert m.kind in ("field", "baked")
        t0, t1 = m.time_range
        assert t0 < t1 and a.time_range is not None
        assert "means" in m.changing and m.nbytes > 0
        assert m.validate(a.count) == []
        mid = 0.5 * (t0 + t1)
        np.testing.assert_allclose(a.splats_at(mid).means, m.sample(mid, a.splats).means)
        assert m.to_baked(a.splats, TIMES).num_frames == TIMES.size
    assert field_view(baked_asset.motion) is None and field_view(None) is None
    assert field_view(convert_frame(asset, "RUB").motion).sim is not None
    assert field_view(asset.motion).sim is None


# ------------------------------------------------------------------------------------ bug 2
@pytest.mark.parametrize("target", ALL_FRAMES)
def test_field_sees_its_own_canonical_splats_after_every_frame_change(monkeypatch, target):
    asset = _field_asset(seed=4)
    spy = _Spy(monkeypatch)
    out = convert_frame(asset, target)
    baked = out.motion.to_baked(out.splats, TIMES)
    spy.assert_all_exactly(asset.splats)
    want = asset.motion.to_baked(asset.splats, TIMES)
    spy.seen.clear()
    assert out.time_range == asset.motion.time_range
    for k, t in enumerate(TIMES):
        _assert_same_splats(
            baked.frame_splats(k, out.splats),
            _converted(want.frame_splats(k, asset.splats), "RDF", target),
            what=f"{target} frame {k}",
        )
        got = out.splats_at(t)
        spy.assert_all_exactly(asset.splats)
        want_t = _converted(asset.motion.sample(t, asset.splats), "RDF", target)
        _assert_same_splats(got, want_t, what=f"{target} t={t}")
        spy.seen.clear()


@pytest.mark.parametrize("chain", CHAINS, ids="-".join)
def test_field_sees_its_own_canonical_splats_through_chains(monkeypatch, chain):
    asset = _field_asset(seed=5)
    spy = _Spy(monkeypatch)
    out = _chain(asset, chain)
    target = chain[-1]
    want = asset.motion.to_baked(asset.splats, TIMES)
    spy.seen.clear()
    baked = out.baked_motion(TIMES)
    spy.assert_all_exactly(asset.splats)
    for k in range(TIMES.size):
        _assert_same_splats(
            baked.frame_splats(k, out.splats),
            _converted(want.frame_splats(k, asset.splats), "RDF", target),
            what=f"{chain} frame {k}",
        )
    # the default bake (metadata fps over the field's range) and the field's own bake agree too
    default = out.baked_motion()
    spy.assert_all_exactly(asset.splats)
    own = asset.motion.to_baked(asset.splats, default.times)
    for k in range(default.num_frames):
        np.testing.assert_allclose(
            _rotations(default.frame_splats(k, out.splats).quats),
            _rotations(_converted(own.frame_splats(k, asset.splats), "RDF", target).quats),
            atol=2e-5,
        )


def test_field_sees_its_own_canonical_splats_through_a_general_similarity(monkeypatch):
    """A non-axis-aligned turn, a scale and a shift (a USD parent xform), between two frame changes."""
    asset = _field_asset(seed=6)
    c, s = np.cos(0.7), np.sin(0.7)
    matrix = np.array([[c, -s, 0, 0.3], [s, c, 0, -1.2], [0, 0, 1, 2.0], [0, 0, 0, 1]]) @ np.diag([2.5, 2.5, 2.5, 1])
    spy = _Spy(monkeypatch)
    out = convert_frame(transform_asset(convert_frame(asset, "RUB"), matrix), "FLU")
    baked = out.baked_motion(TIMES)
    spy.assert_all_exactly(asset.splats)
    want = asset.motion.to_baked(asset.splats, TIMES)
    spy.seen.clear()
    for k in range(TIMES.size):
        ref = convert_frame(
            transform_asset(
                convert_frame(
                    SplatAsset(want.frame_splats(k, asset.splats), None, asset.metadata.replace(fps=None)), "RUB"
                ),
                matrix,
            ),
            "FLU",
        ).splats
        got = baked.frame_splats(k, out.splats)
        np.testing.assert_allclose(got.means, ref.means, atol=2e-5)
        np.testing.assert_allclose(_rotations(got.quats), _rotations(ref.quats), atol=2e-5)
        np.testing.assert_allclose(got.scales, ref.scales, rtol=2e-5)


def test_converted_canonical_quaternions_carry_the_wrappers_sign():
    """After RDF → RUB → RDF the canonical quaternions are the original ones, bit for bit, sign included."""
    asset = _field_asset(seed=7)
    back = _chain(asset, ("RUB", "FLU", "RDF"))
    assert back.motion is asset.motion
    np.testing.assert_array_equal(back.splats.quats, asset.splats.quats)
    np.testing.assert_array_equal(back.splats.means, asset.splats.means)


def test_bake_and_rebake_of_a_wrapped_field(monkeypatch):
    asset = _field_asset(seed=8)
    rub = convert_frame(asset, "RUB")
    spy = _Spy(monkeypatch)
    got = bake(rub, times=TIMES)
    again = rebake(rub, frames=5)
    spy.assert_all_exactly(asset.splats)
    want = asset.motion.to_baked(asset.splats, TIMES)
    for k in range(TIMES.size):
        _assert_same_splats(
            got.frame_splats(k, rub.splats), _converted(want.frame_splats(k, asset.splats), "RDF", "RUB")
        )
    cache = again.motion.to_baked(again.splats)
    own = asset.motion.to_baked(asset.splats, cache.times)
    for k in range(cache.num_frames):
        _assert_same_splats(
            cache.frame_splats(k, again.splats), _converted(own.frame_splats(k, asset.splats), "RDF", "RUB")
        )
    assert field_view(again.motion).cache_problems(again.splats) == []


# ------------------------------------------------------------------------------------ through files
@pytest.mark.parametrize("suffix", [".usdc", ".glb"])
def test_rdf_field_asset_saved_and_loaded_keeps_its_rotations(tmp_path, suffix):
    if suffix == ".usdc":
        pytest.importorskip("pxr")
    asset = _field_asset(seed=9, fps=4.0)
    path = tmp_path / f"walk{suffix}"
    animus3d_io.save(asset, path)
    back = animus3d_io.load(path)
    frame = back.metadata.frame.code
    assert frame != "RDF" and isinstance(back.motion, TransformedMotion)
    stored = back.baked_motion()  # the frames written to the file (the field's cache)
    own = asset.motion.to_baked(asset.splats, stored.times)
    fresh = bake(back, times=stored.times)  # evaluated again from the stored field (to_baked would return the cache)
    for k in range(stored.num_frames):
        want = _converted(own.frame_splats(k, asset.splats), "RDF", frame)
        for name, baked in (("stored", stored), ("re-evaluated", fresh)):
            got = baked.frame_splats(k, back.splats)
            np.testing.assert_allclose(
                _rotations(got.quats), _rotations(want.quats), atol=1e-4, err_msg=f"{name} frame {k}"
            )
            np.testing.assert_allclose(got.means, want.means, atol=1e-4, err_msg=f"{name} frame {k}")
    for t in TIMES:
        want = _converted(asset.motion.sample(t, asset.splats), "RDF", frame)
        got = back.splats_at(t)
        np.testing.assert_allclose(_rotations(got.quats), _rotations(want.quats), atol=1e-4, err_msg=f"t={t}")
        np.testing.assert_allclose(got.means, want.means, atol=1e-4, err_msg=f"t={t}")
    assert field_view(back.motion).cache_problems(back.splats) == []
    home = convert_frame(back, "RDF")  # back in the field's frame: the field itself, on its own splats
    assert isinstance(home.motion, FieldDrivenMotion)
    np.testing.assert_allclose(home.splats.quats, asset.splats.quats, atol=1e-6)  # sign included
