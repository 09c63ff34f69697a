"""The numpy motion field: identity, hand-built fields, a slow reference, clamping, baking, config."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from animus3d_io import Metadata, SplatAsset, validate
from animus3d_io.errors import FormatError
from animus3d_io.field import (
    PLANES,
    FieldDrivenMotion,
    GridConfig,
    MLPConfig,
    MotionField,
    MotionFieldConfig,
    apply_offsets,
    bake,
    bake_field,
    bounds_for,
    evaluate,
    evaluate_many,
    rebake,
)
from tests.strategies import random_splats

ALL_HEADS = ("dpos", "drot", "dscale", "dopacity")


def tiny_config(**changes) -> MotionFieldConfig:
    """A small field: 2 levels, 3 features, odd resolutions so a transposed axis shows."""
    base = MotionFieldConfig(
        bounds_min=(-1.0, -0.5, -2.0),
        bounds_max=(1.0, 1.5, 0.0),
        time_range=(0.5, 2.5),
        grid=GridConfig(resolution=(5, 6, 7, 4), multires=(1, 2), features=3),
        mlp=MLPConfig(trunk_width=8, trunk_depth=2, head_width=6, head_depth=2),
        heads=ALL_HEADS,
    )
    return base.replace(**changes)


def random_field(config: MotionFieldConfig, seed: int = 0, scale: float = 0.5) -> MotionField:
    """Random planes around 1 and random MLP weights: every path of the field matters."""
    rng = np.random.default_rng(seed)
    arrays = {}
    for name, shape in config.array_shapes().items():
        if ".plane_" in name:
            arrays[name] = (1.0 + scale * rng.standard_normal(shape)).astype(np.float32)
        else:
            arrays[name] = (scale * rng.standard_normal(shape)).astype(np.float32)
    return MotionField(config, arrays)


_TINY = tiny_config()
IN_TINY_BOUNDS = {
    "sh_degree": 0,
    "means_box": (_TINY.bounds_min, _TINY.bounds_max),
    "scale_range": (0.01, 0.1),
    "opacity_range": (0.05, 0.95),
    "sh_scale": 0.3,
}
"""``random_splats`` options for these tests: means inside ``tiny_config()``'s bounds, small σ and α
away from 0 and 1 (the dopacity head adds in logit space)."""


# ---------------------------------------------------------------------------------- reference
def reference_offsets(field: MotionField, means: np.ndarray, t: float) -> dict[str, np.ndarray]:
    """A slow, direct float64 implementation of docs/motion_field.md, one point at a time."""
    cfg = field.config
    lo, hi = np.asarray(cfg.bounds_min), np.asarray(cfg.bounds_max)
    t0, t1 = cfg.time_range
    tau = min(1.0, max(-1.0, 2 * (t - t0) / (t1 - t0) - 1))
    out = {h.name: [] for h in cfg.heads}
    for p in np.asarray(means, np.float64):
        coord = np.clip(2 * (p - lo) / (hi - lo) - 1, -1, 1).tolist() + [tau]
        feats = []
        for level in range(cfg.grid.levels):
            f = np.ones(cfg.grid.features)
            for name, a, b in PLANES:
                plane = field.plane(level, name).astype(np.float64)
                pa = (coord[a] + 1) / 2 * (plane.shape[1] - 1)
                pb = (coord[b] + 1) / 2 * (plane.shape[2] - 1)
                i, j = min(int(np.floor(pa)), plane.shape[1] - 2), min(int(np.floor(pb)), plane.shape[2] - 2)
                u, v = pa - i, pb - j
                f = f * (
                    (1 - u) * (1 - v) * plane[:, i, j]
                    + (1 - u) * v * plane[:, i, j + 1]
                    + u * (1 - v) * plane[:, i + 1, j]
                    + u * v * plane[:, i + 1, j + 1]
                )
            feats.append(f)
        h = np.concatenate(feats)
        for k in range(cfg.mlp.trunk_depth):
            h = np.maximum(field.arrays[f"mlp.trunk.{k}.weight"] @ h + field.arrays[f"mlp.trunk.{k}.bias"], 0)
        for head in cfg.heads:
            y = h
            for k in range(cfg.mlp.head_depth):
                y = field.arrays[f"head.{head.name}.{k}.weight"] @ y + field.arrays[f"head.{head.name}.{k}.bias"]
                if k < cfg.mlp.head_depth - 1:
                    y = np.maximum(y, 0)
            out[head.name].append(y)
    return {k: np.array(v) for k, v in out.items()}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_evaluation_matches_the_slow_reference(seed):
    field = random_field(tiny_config(), seed=seed)
    rng = np.random.default_rng(10 + seed)
    means = rng.uniform((-1.4, -0.9, -2.5), (1.4, 1.9, 0.4), (40, 3)).astype(np.float32)  # some outside
    for t in (0.5, 1.234, 2.5, -3.0, 9.0):
        fast = evaluate(field, means, t, chunk=16)
        ref = reference_offsets(field, means, t)
        np.testing.assert_allclose(fast.dmeans, ref["dpos"], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(fast.dquats, ref["drot"], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(fast.dscales, ref["dscale"], rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(fast.dopacities, ref["dopacity"][:, 0], rtol=1e-4, atol=1e-4)


# ---------------------------------------------------------------------------------- identity
def test_new_field_is_the_identity_at_every_time():
    cfg = tiny_config()
    field = MotionField.initial(cfg, seed=3)
    splats = random_splats(0, 50, **IN_TINY_BOUNDS)
    for t in (0.5, 1.0, 2.5, 7.0):
        off = evaluate(field, splats.means, t)
        for a in (off.dmeans, off.dquats, off.dscales, off.dopacities):
            assert not a.any()
        moved = apply_offsets(splats, off)
        np.testing.assert_array_equal(moved.means, splats.means)
        np.testing.assert_allclose(moved.quats, splats.quats, atol=1e-7)
        np.testing.assert_allclose(moved.scales, splats.scales, rtol=1e-6)
        np.testing.assert_allclose(moved.opacities, splats.opacities, atol=1e-6)


def test_zeroed_heads_of_a_random_field_are_the_identity():
    cfg = tiny_config()
    field = random_field(cfg, seed=5)
    last = cfg.mlp.head_depth - 1
    zero = lambda k: k.startswith("head.") and f".{last}." in k  # noqa: E731
    arrays = {k: (np.zeros_like(v) if zero(k) else v) for k, v in field.arrays.items()}
    off = evaluate(MotionField(cfg, arrays), random_splats(0, 30, **IN_TINY_BOUNDS).means, 1.7)
    assert not off.dmeans.any() and not off.dquats.any() and not off.dscales.any() and not off.dopacities.any()


def test_time_planes_at_one_make_the_field_static():
    cfg = tiny_config()
    field = random_field(cfg, seed=6)
    arrays = {k: (np.ones_like(v) if k.endswith("t") and ".plane_" in k else v) for k, v in field.arrays.items()}
    static = MotionField(cfg, arrays)
    means = random_splats(0, 30, **IN_TINY_BOUNDS).means
    a, b = evaluate(static, means, 0.5), evaluate(static, means, 2.4)
    np.testing.assert_array_equal(a.dmeans, b.dmeans)
    assert np.abs(a.dmeans).max() > 0


# ---------------------------------------------------------------------------------- hand-built fields
def linear_field(
    direction: np.ndarray, space_plane: str | None = None, space_axis: int | None = None, resolution=(5, 6, 7, 9)
) -> MotionField:
    """A field with ``dx = direction · τ`` (or ``direction · u_axis · τ`` when a space plane encodes u).

    One feature, one level: the xt plane holds τ at its texels (bilinear interpolation of a linear
    function is exact); every other plane holds 1, except ``space_plane``, which holds the
    normalised coordinate of ``space_axis`` (0 = its a axis, 1 = its b axis). The trunk splits the
    feature f into relu(f), relu(−f), the hidden head layer passes both, the last layer subtracts.
    """
    cfg = MotionFieldConfig(
        bounds_min=(-2.0, 0.0, 1.0),
        bounds_max=(2.0, 3.0, 5.0),
        time_range=(1.0, 3.0),
        grid=GridConfig(resolution=resolution, multires=(1,), features=1),
        mlp=MLPConfig(trunk_width=2, trunk_depth=1, head_width=2, head_depth=2),
        heads=("dpos",),
    )
    arrays = {}
    for name, shape in cfg.array_shapes().items():
        arrays[name] = np.ones(shape, np.float32)
    rt = cfg.grid.resolution[3]
    arrays["level0.plane_xt"] = np.broadcast_to(
        np.linspace(-1, 1, rt, dtype=np.float32), cfg.array_shapes()["level0.plane_xt"]
    ).copy()
    if space_plane is not None:
        shape = cfg.array_shapes()[f"level0.plane_{space_plane}"]
        ramp = np.linspace(-1, 1, shape[1 + space_axis], dtype=np.float32)
        arrays[f"level0.plane_{space_plane}"] = (
            ramp[None, :, None] if space_axis == 0 else ramp[None, None, :]
        ) * np.ones(shape, np.float32)
    arrays["mlp.trunk.0.weight"] = np.array([[1.0], [-1.0]], np.float32)
    arrays["mlp.trunk.0.bias"] = np.zeros(2, np.float32)
    arrays["head.dpos.0.weight"] = np.eye(2, dtype=np.float32)
    arrays["head.dpos.0.bias"] = np.zeros(2, np.float32)
    d = np.asarray(direction, np.float32)
    arrays["head.dpos.1.weight"] = np.stack([d, -d], axis=1)
    arrays["head.dpos.1.bias"] = np.zeros(3, np.float32)
    return MotionField(cfg, arrays)


def test_hand_built_field_translates_by_a_tau():
    a = np.array([0.3, -1.2, 2.0])
    field = linear_field(a)
    splats = random_splats(0, 64, 0, means_box=((-3, -1, 0), (3, 4, 6)))  # inside and outside the bounds
    for t in np.linspace(0.0, 4.0, 17):
        tau = np.clip(2 * (t - 1.0) / 2.0 - 1, -1, 1)
        off = evaluate(field, splats.means, float(t))
        np.testing.assert_allclose(off.dmeans, np.broadcast_to(a * tau, (64, 3)), atol=2e-6)


@pytest.mark.parametrize("plane,axis", [(p, k) for p, _, b in PLANES if b != 3 for k in (0, 1)])
def test_hand_built_field_knows_each_plane_axis(plane, axis):
    """Plane ``ab`` has shape [F, R_a, R_b]; its axis 1 runs along a, axis 2 along b."""
    a = np.array([1.0, 0.5, -0.25])
    field = linear_field(a, plane, axis)
    coord_index = dict(zip("xyz", range(3)))[plane[axis]]
    cfg = field.config
    splats = random_splats(0, 64, 0, means_box=(cfg.bounds_min, cfg.bounds_max))
    lo, hi = np.asarray(cfg.bounds_min), np.asarray(cfg.bounds_max)
    u = 2 * (splats.means.astype(np.float64) - lo) / (hi - lo) - 1
    for t in (1.0, 1.7, 3.0):
        tau = 2 * (t - 1.0) / 2.0 - 1
        off = evaluate(field, splats.means, t)
        np.testing.assert_allclose(off.dmeans, a * (u[:, coord_index] * tau)[:, None], atol=3e-6)


def test_points_outside_the_bounds_are_clamped_never_nan():
    field = random_field(tiny_config(), seed=4)
    cfg = field.config
    inside = random_splats(0, 20, **IN_TINY_BOUNDS).means.astype(np.float64)
    far = inside.copy()
    far[:, 0] = np.where(np.arange(20) % 2, 1e30, -1e30)
    clamped = inside.copy()
    clamped[:, 0] = np.where(np.arange(20) % 2, cfg.bounds_max[0], cfg.bounds_min[0])
    a, b = evaluate(field, far, 1.0), evaluate(field, clamped, 1.0)
    assert np.isfinite(a.dmeans).all()
    np.testing.assert_allclose(a.dmeans, b.dmeans, atol=1e-6)
    late, end = evaluate(field, inside, 1e9), evaluate(field, inside, cfg.time_range[1])
    np.testing.assert_array_equal(late.dmeans, end.dmeans)


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.array([[0.0, 0.0, 0.0], [0.0, np.nan, 0.0]]), r"means: row 1: .*not finite"),
        (np.array([[np.inf, 0.0, 0.0]]), r"means: row 0: .*not finite"),
        (np.zeros((4, 2)), r"means: shape \[4, 2\]: must be \[N, 3\]"),
    ],
)
def test_bad_positions_raise_located_errors(bad, match):
    with pytest.raises(ValueError, match=match):
        evaluate(random_field(tiny_config()), bad, 1.0)


def test_chunking_does_not_change_the_result():
    field = random_field(tiny_config(), seed=7)
    means = random_splats(0, 100, **IN_TINY_BOUNDS).means
    whole = evaluate_many(field, means, np.array([0.7, 1.9]), chunk=65536)
    parts = evaluate_many(field, means, np.array([0.7, 1.9]), chunk=7)
    np.testing.assert_allclose(parts.dmeans, whole.dmeans, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(parts.dquats, whole.dquats, rtol=1e-6, atol=1e-6)


# ---------------------------------------------------------------------------------- baking
def test_baking_at_2t_minus_1_frames_agrees_with_evaluation():
    field = random_field(tiny_config(), seed=8, scale=0.2)
    splats = random_splats(0, 40, **IN_TINY_BOUNDS)
    asset = SplatAsset(splats, FieldDrivenMotion(field), Metadata(name="walk"))
    frames = 2 * 16 - 1
    baked = bake(asset, frames=frames)
    assert baked.num_frames == frames
    np.testing.assert_allclose(baked.times, np.linspace(0.5, 2.5, frames))
    for k, t in enumerate(baked.times):
        moved = apply_offsets(splats, evaluate(field, splats.means, float(t)))
        np.testing.assert_allclose(baked.frame_splats(k, splats).means, moved.means, atol=1e-6)
        np.testing.assert_allclose(baked.quats[k], moved.quats, atol=1e-6)
        np.testing.assert_allclose(baked.scales[k], moved.scales, rtol=1e-6)
        np.testing.assert_allclose(baked.opacities[k], moved.opacities, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(baked.quats, axis=-1), 1.0, atol=1e-6)
    assert validate(asset.replace(motion=baked)) == []


def test_bake_times_by_fps_frames_and_defaults():
    field = random_field(tiny_config(), seed=9)
    asset = SplatAsset(random_splats(0, 5, **IN_TINY_BOUNDS), FieldDrivenMotion(field))
    np.testing.assert_allclose(bake(asset, fps=2).times, [0.5, 1.0, 1.5, 2.0, 2.5])
    assert bake(asset).num_frames == field.config.frames
    np.testing.assert_allclose(bake(asset.replace(metadata=Metadata(fps=1.0))).times, [0.5, 1.5, 2.5])
    with pytest.raises(ValueError, match="at most one of times, fps, frames"):
        bake(asset, fps=2, frames=3)
    with pytest.raises(ValueError, match=r"fps -1: must be a positive number"):
        bake(asset, fps=-1)
    with pytest.raises(ValueError, match="has no motion field"):
        bake(asset.replace(motion=None))


def test_field_motion_cache_and_rebake():
    field = random_field(tiny_config(), seed=11, scale=0.2)
    splats = random_splats(0, 12, **IN_TINY_BOUNDS)
    motion = FieldDrivenMotion(field)
    assert motion.kind == "field" and motion.authoritative == "field"
    fresh = motion.to_baked(splats)
    assert fresh.num_frames == field.config.frames
    cached = motion.with_baked(fresh)
    assert cached.to_baked(splats) is fresh
    assert cached.cache_problems(splats) == []
    asset = rebake(SplatAsset(splats, motion), fps=4)
    assert asset.metadata.fps == 4 and asset.metadata.time_range == (0.5, 2.5)
    assert asset.motion.baked.num_frames == 9 and asset.motion.field is field
    stale = FieldDrivenMotion(random_field(tiny_config(), seed=12, scale=0.2), fresh)
    problems = stale.cache_problems(splats)
    assert problems and problems[0].attribute == "motion.baked.offsets"
    np.testing.assert_allclose(
        motion.sample(1.3, splats).means,
        bake_field(field, splats, np.array([1.3])).frame_splats(0, splats).means,
        atol=1e-6,
    )


def test_validate_reports_a_bad_cache_under_motion_baked():
    field = MotionField.initial(tiny_config())
    splats = random_splats(0, 6, **IN_TINY_BOUNDS)
    good = FieldDrivenMotion(field).to_baked(splats)
    wrong = good.__class__(times=good.times, offsets=good.offsets[:, :5])
    assert validate(SplatAsset(splats, FieldDrivenMotion(field, good))) == []
    problems = validate(SplatAsset(splats, FieldDrivenMotion(field, wrong)))
    assert [p.attribute for p in problems] == ["motion.baked.offsets"]


# ---------------------------------------------------------------------------------- config and arrays
def test_array_names_and_summary():
    cfg = tiny_config()
    names = list(cfg.array_shapes())
    assert names[:6] == [f"level0.plane_{p}" for p in ("xy", "xz", "yz", "xt", "yt", "zt")]
    assert cfg.array_shapes()["level1.plane_xt"] == (3, 10, 4)  # time keeps R_t at every level
    assert cfg.array_shapes()["level0.plane_yz"] == (3, 6, 7)
    assert "mlp.trunk.1.weight" in names and "head.dopacity.1.bias" in names
    field = MotionField.initial(cfg)
    summary = field.summary()
    assert set(summary) >= {"size", "levels", "heads", "time range"}
    assert field.nbytes == 4 * cfg.num_parameters
    assert "dpos (add), drot (add_normalize)" in summary["heads"]


configs = st.builds(
    lambda res, mult, f, tw, td, hw, hd, heads, t0, dt, lo, ext, frames: MotionFieldConfig(
        bounds_min=lo,
        bounds_max=tuple(a + b for a, b in zip(lo, ext)),
        time_range=(t0, t0 + dt),
        frames=frames,
        grid=GridConfig(resolution=res, multires=mult, features=f),
        mlp=MLPConfig(trunk_width=tw, trunk_depth=td, head_width=hw, head_depth=hd),
        heads=("dpos",) + heads,
    ),
    st.tuples(*[st.integers(2, 64)] * 4),
    st.lists(st.integers(1, 4), min_size=1, max_size=3).map(tuple),
    st.integers(1, 64),
    st.integers(1, 128),
    st.integers(1, 3),
    st.integers(1, 128),
    st.integers(1, 3),
    st.sampled_from([(), ("drot",), ("drot", "dscale"), ("dopacity", "drot", "dscale")]),
    st.floats(-100, 100),
    st.floats(0.01, 100),
    st.tuples(*[st.floats(-1e3, 1e3)] * 3),
    st.tuples(*[st.floats(1e-3, 1e3)] * 3),
    st.integers(2, 200),
)


@settings(max_examples=25, deadline=None)
@given(configs)
def test_config_json_round_trip(cfg):
    import json

    data = json.loads(json.dumps(cfg.to_json()))
    assert MotionFieldConfig.from_json(data) == cfg


def _good_json():
    return tiny_config().to_json()


def _mutate(path, value):
    data = _good_json()
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "data,match",
    [
        (_mutate(("format",), "kplanes"), r"format: value 'kplanes'"),
        (_mutate(("version",), 2), r"version: value 2"),
        (_mutate(("grid", "resolution"), [64, 64, 64]), r"grid/resolution: value \[64, 64, 64\]"),
        (_mutate(("grid", "resolution"), [64, 64, 1, 25]), r"grid/resolution/2: value 1"),
        (_mutate(("grid", "combine_planes"), "sum"), r"grid/combine_planes: value 'sum'"),
        (_mutate(("grid", "align_corners"), False), r"grid/align_corners: value False"),
        (_mutate(("time", "range"), [0.0]), r"time/range: value \[0.0\]"),
        (_mutate(("time", "range"), [1.0, 1.0]), r"time_range \[1.0, 1.0\]: must be finite with t1 > t0"),
        (_mutate(("bounds", "max"), [1.0, -1.0, 0.0]), r"bounds min .* max .*: must be finite with max > min"),
        (_mutate(("mlp", "trunk_depth"), 0), r"mlp/trunk_depth: value 0"),
        (_mutate(("mlp",), KeyError), r"'mlp' is a required property"),
        (_mutate(("heads",), [{"name": "drot"}]), r"heads \['drot'\]: need 'dpos' first"),
        (_mutate(("heads",), [{"name": "dpos", "size": 4}]), r"head 'dpos': size 4: must be 3"),
        (_mutate(("heads",), [{"name": "dpos", "apply": "logit_add"}]), r"head 'dpos': apply 'logit_add'"),
        (_mutate(("heads",), [{"name": "dcolor"}]), r"heads/0/name: value 'dcolor'"),
        (_mutate(("extra",), 1), r"Additional properties are not allowed \('extra'"),
    ],
)
def test_malformed_configs_are_refused_with_located_messages(data, match):
    with pytest.raises(ValueError, match=match):
        MotionFieldConfig.from_json(data)


def _arrays_with(change):
    cfg = tiny_config()
    arrays = dict(MotionField.initial(cfg).arrays)
    change(arrays)
    return cfg, arrays


@pytest.mark.parametrize(
    "change,match",
    [
        (lambda a: a.pop("level1.plane_zt"), r"property 'level1.plane_zt': motion field array missing"),
        (lambda a: a.update(bogus=np.zeros(3, np.float32)), r"property 'bogus': unexpected motion field array"),
        (
            lambda a: a.update({"mlp.trunk.0.bias": np.zeros(9, np.float32)}),
            r"property 'mlp.trunk.0.bias': value \[9\]: shape must be \[8\]",
        ),
        (
            lambda a: a.update({"head.dpos.1.weight": np.zeros((3, 6), np.float16)}),
            r"property 'head.dpos.1.weight': value 'float16': motion field arrays must be float32",
        ),
        (
            lambda a: a.update({"level0.plane_xy": np.full((3, 5, 6), np.nan, np.float32)}),
            r"property 'level0.plane_xy': value nan: not finite at index \[0, 0, 0\]",
        ),
    ],
)
def test_malformed_arrays_are_refused_with_located_messages(change, match):
    cfg, arrays = _arrays_with(change)
    with pytest.raises(FormatError, match=match):
        MotionField(cfg, arrays, source="walk.usda")


def test_arrays_are_copied_and_read_only():
    cfg = tiny_config()
    arrays = dict(MotionField.initial(cfg).arrays)
    src = {k: v.copy() for k, v in arrays.items()}
    field = MotionField(cfg, src)
    src["level0.plane_xy"][:] = 0
    assert field.arrays["level0.plane_xy"].any()
    with pytest.raises(ValueError):
        field.arrays["level0.plane_xy"][0, 0, 0] = 1


def test_bounds_for_pads_and_handles_flat_axes():
    lo, hi = bounds_for(np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]]), margin=0.1)
    np.testing.assert_allclose(lo, [-0.2, -0.2, 0.8])
    np.testing.assert_allclose(hi, [2.2, 0.2, 1.2])
    MotionFieldConfig(bounds_min=lo, bounds_max=hi)
