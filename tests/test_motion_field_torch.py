"""The torch motion field against the numpy one, its gradients, and its name mapping."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

torch = pytest.importorskip("torch")

from animus3d_io.field import (  # noqa: E402
    FieldDrivenMotion,
    GridConfig,
    MLPConfig,
    MotionFieldConfig,
    bake_field,
    evaluate_many,
)
from animus3d_train.motion_field import TorchMotionField  # noqa: E402

from .strategies import random_splats  # noqa: E402
from .test_motion_field import IN_TINY_BOUNDS, random_field, tiny_config  # noqa: E402


def _torch_offsets(module, means, times, dtype=torch.float32):
    with torch.no_grad():
        return module(torch.from_numpy(np.asarray(means)).to(dtype), torch.from_numpy(np.asarray(times)))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 60), outside=st.floats(0.0, 0.6))
def test_torch_equals_numpy_on_random_fields_and_points(seed, n, outside):
    field = random_field(tiny_config(), seed=seed, scale=0.3)
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(field.config.bounds_min), np.asarray(field.config.bounds_max)
    pad = outside * (hi - lo)
    means = rng.uniform(lo - pad, hi + pad, (n, 3)).astype(np.float32)
    times = np.array([-1.0, 0.5, 0.5 + 2 * rng.random(), 2.5, 4.0])
    ref = evaluate_many(field, means, times)
    out = _torch_offsets(TorchMotionField.from_field(field), means, times)
    for name in ("dmeans", "dquats", "dscales", "dopacities"):
        np.testing.assert_allclose(getattr(out, name).numpy(), getattr(ref, name), rtol=1e-5, atol=1e-5, err_msg=name)


def test_torch_equals_numpy_with_default_config_sizes():
    cfg = MotionFieldConfig(grid=GridConfig(features=8))  # default resolutions, fewer features: fast
    field = random_field(cfg, seed=3, scale=0.1)
    means = np.random.default_rng(0).uniform(-1.1, 1.1, (300, 3)).astype(np.float32)
    times = np.linspace(0, 1, 5)
    ref = evaluate_many(field, means, times)
    out = _torch_offsets(TorchMotionField.from_field(field), means, times)
    np.testing.assert_allclose(out.dmeans.numpy(), ref.dmeans, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.dquats.numpy(), ref.dquats, rtol=1e-5, atol=1e-5)


def test_apply_equals_numpy_baking():
    field = random_field(tiny_config(), seed=4, scale=0.2)
    splats = random_splats(0, 30, **IN_TINY_BOUNDS)
    times = np.linspace(0.5, 2.5, 7)
    baked = bake_field(field, splats, times)
    module = TorchMotionField.from_field(field)
    t = lambda a: torch.from_numpy(np.asarray(a))  # noqa: E731
    with torch.no_grad():
        means_t, quats_t, scales_t, opac_t = module.apply(
            t(splats.means), t(splats.quats), t(splats.scales), t(splats.opacities), t(times)
        )
    np.testing.assert_allclose(means_t.numpy(), splats.means[None] + baked.offsets, atol=1e-5)
    np.testing.assert_allclose(quats_t.numpy(), baked.quats, atol=1e-5)
    np.testing.assert_allclose(scales_t.numpy(), baked.scales, rtol=1e-5)
    np.testing.assert_allclose(opac_t.numpy(), baked.opacities, atol=1e-5)


def test_new_module_is_the_identity_and_heads_default():
    cfg = tiny_config(heads=("dpos",))
    module = TorchMotionField(cfg)
    splats = random_splats(0, 20, **IN_TINY_BOUNDS)
    t = lambda a: torch.from_numpy(np.asarray(a))  # noqa: E731
    with torch.no_grad():
        out = module(t(splats.means), torch.tensor([0.5, 1.5]))
        means_t, quats_t, scales_t, opac_t = module.apply(
            t(splats.means), t(splats.quats), t(splats.scales), t(splats.opacities), torch.tensor([0.5, 1.5])
        )
    assert out.dmeans.shape == (2, 20, 3) and out.dquats.shape == (2, 20, 4)
    assert not out.dmeans.any() and not out.dquats.any() and out.dscales is None and out.dopacities is None
    np.testing.assert_array_equal(means_t.numpy(), np.broadcast_to(splats.means, (2, 20, 3)))
    np.testing.assert_allclose(quats_t.numpy(), np.broadcast_to(splats.quats, (2, 20, 4)), atol=1e-7)
    assert scales_t.shape == (2, 20, 3) and opac_t.shape == (2, 20)
    # the numpy twin of a new torch module is the identity too
    off = evaluate_many(module.to_field(), splats.means, np.array([0.5, 2.0]))
    assert not off.dmeans.any()


def test_names_map_one_to_one_and_round_trip_bit_exact():
    cfg = tiny_config()
    field = random_field(cfg, seed=5)
    module = TorchMotionField.from_field(field)
    names = [name for name, _ in module.named_field_arrays()]
    assert names == list(cfg.array_shapes())
    mapped = {id(p) for _, p in module.named_field_arrays()}
    assert mapped == {id(p) for p in module.parameters()}
    assert len(module.grid_parameters()) == 6 * cfg.grid.levels
    assert len(module.grid_parameters()) + len(module.mlp_parameters()) == len(list(module.parameters()))
    back = module.to_field()
    assert back.equals(field)
    assert FieldDrivenMotion(back).field.config == cfg


def test_trained_parameters_come_back_through_to_field():
    cfg = tiny_config()
    module = TorchMotionField(cfg)
    opt = torch.optim.Adam(module.parameters(), lr=1e-2)
    means = torch.from_numpy(random_splats(0, 32, **IN_TINY_BOUNDS).means)
    times = torch.tensor([0.5, 1.5, 2.5], dtype=torch.float64)
    target = torch.randn(3, 32, 3) * 0.1
    for _ in range(5):
        opt.zero_grad()
        loss = (module(means, times).dmeans - target).square().mean()
        loss.backward()
        opt.step()
    field = module.to_field()
    with torch.no_grad():
        out = module(means, times)
    ref = evaluate_many(field, means.numpy(), times.numpy())
    assert np.abs(ref.dmeans).max() > 0
    np.testing.assert_allclose(out.dmeans.numpy(), ref.dmeans, rtol=1e-5, atol=1e-5)


def test_gradients_are_correct_gradcheck_float64():
    cfg = MotionFieldConfig(
        bounds_min=(-1.0, -1.0, -1.0),
        bounds_max=(1.0, 2.0, 1.0),
        time_range=(0.0, 2.0),
        grid=GridConfig(resolution=(3, 4, 3, 3), multires=(1, 2), features=2),
        mlp=MLPConfig(trunk_width=4, trunk_depth=1, head_width=3, head_depth=2),
        heads=("dpos", "drot", "dscale", "dopacity"),
    )
    module = TorchMotionField.from_field(random_field(cfg, seed=6, scale=0.4)).double()
    keys = {id(p): k for k, p in module.named_parameters()}
    state_keys = [keys[id(p)] for _, p in module.named_field_arrays()]
    params = tuple(p.detach().clone().requires_grad_(True) for _, p in module.named_field_arrays())
    gen = torch.Generator().manual_seed(0)
    means = (torch.rand(5, 3, generator=gen, dtype=torch.float64) * 1.8 - 0.9).requires_grad_(True)
    times = torch.tensor([0.3, 1.1], dtype=torch.float64)

    def offsets(pos, *flat):
        out = torch.func.functional_call(module, dict(zip(state_keys, flat)), (pos, times))
        return out.dmeans, out.dquats, out.dscales, out.dopacities

    assert torch.autograd.gradcheck(offsets, (means, *params), eps=1e-6, atol=1e-5, rtol=1e-4)

    quats = torch.nn.functional.normalize(torch.randn(5, 4, generator=gen, dtype=torch.float64), dim=-1)
    scales = torch.rand(5, 3, generator=gen, dtype=torch.float64) * 0.1 + 0.01
    opac = torch.rand(5, generator=gen, dtype=torch.float64) * 0.8 + 0.1
    inputs = tuple(x.detach().clone().requires_grad_(True) for x in (means, quats, scales, opac))
    assert torch.autograd.gradcheck(lambda *x: module.apply(*x, times), inputs, eps=1e-6, atol=1e-5, rtol=1e-4)
