"""Guidance against the exact Gaussian denoiser: DDIM inversion round trips, MSD and SDS
gradients equal their closed forms."""

from __future__ import annotations

import dataclasses

import pytest

torch = pytest.importorskip("torch")

from animus3d_train.config import GuidanceConfig  # noqa: E402
from animus3d_train.guidance import compute_guidance, ddim_denoise, ddim_invert, timestep_at, timestep_grid, weight  # noqa: E402
from animus3d_train.priors import FixedGaussianPrior, PriorCondition, ddim_alphas_cumprod, gaussian_eps  # noqa: E402

SHAPE = (2, 3, 4, 6, 6)  # [B, C, T, h, w]


def _setup(seed: int = 0, sigma: float = 0.1):
    g = torch.Generator().manual_seed(seed)
    mu_d = torch.rand(SHAPE, generator=g) * 2 - 1
    mu_s = torch.rand(SHAPE, generator=g) * 2 - 1
    prior = FixedGaussianPrior(mu_d, mu_s, sigma=sigma, text_leak=0.0)
    return g, mu_d, mu_s, prior


def test_schedule_is_the_ddim_scaled_linear_one():
    acp = ddim_alphas_cumprod()
    assert acp.shape == (1000,)
    assert float(acp[0]) == pytest.approx(1 - 0.00085, rel=1e-12)
    assert float(acp[-1]) == pytest.approx(0.0046585, rel=1e-3)
    assert bool((acp[1:] < acp[:-1]).all())


def test_timestep_grid_and_schedule():
    assert timestep_grid(600, 3) == (0, 200, 400, 600)
    assert timestep_grid(2, 5) == (0, 1, 2)
    with pytest.raises(ValueError, match="target timestep 0"):
        timestep_grid(0, 5)
    cfg = GuidanceConfig(t_max=0.98, t_min=0.3)
    g = torch.Generator().manual_seed(0)
    ts = [timestep_at(cfg, k, 11, g) for k in range(11)]
    assert ts[0] == 980 and ts[-1] == 300 and ts == sorted(ts, reverse=True)
    rnd = dataclasses.replace(cfg, t_schedule="random")
    draws = [timestep_at(rnd, 0, 11, g) for _ in range(200)]
    assert min(draws) >= 300 and max(draws) <= 980 and len(set(draws)) > 50


@pytest.mark.parametrize("t", [200, 600, 900])
def test_ddim_inversion_then_denoising_returns_x0(t):
    """Invert, then denoise over the same grid: back to x₀, better with more steps.

    Naive DDIM inversion is first order (ε is taken at the start of each interval), so the
    round trip converges like 1/steps; with one step per timestep it is within 0.02 of x₀
    (values in [−1, 1]); what is left comes from the 1000-step schedule itself near t = 0.
    """
    g, mu, _, prior = _setup()
    x0 = mu + 0.1 * torch.randn(SHAPE, generator=g)
    cond = PriorCondition("p", distribution="dynamic")
    errors = []
    for steps in (10, 100, t):
        inv = ddim_invert(prior, x0, t, cond, steps)
        back = ddim_denoise(prior, inv.latents, t, cond, steps)
        errors.append(float((back - x0).abs().max()))
    assert errors[2] < 0.02, errors
    assert errors[2] < errors[1] < errors[0], errors  # converges with more steps


def test_ddim_inversion_follows_the_exact_flow():
    """For x₀ ~ N(μ, s²), the probability-flow ODE is x_t = √ᾱ_t μ + σ_t/σ_0 (x_0 − √ᾱ_0 μ)."""
    g, mu, _, prior = _setup()
    x0 = mu + 0.1 * torch.randn(SHAPE, generator=g)
    acp, s, t = ddim_alphas_cumprod(), 0.1, 700
    sig = lambda k: float((acp[k] * s**2 + 1 - acp[k]).sqrt())  # noqa: E731
    exact = float(acp[t].sqrt()) * mu + sig(t) / sig(0) * (x0 - float(acp[0].sqrt()) * mu)
    inv = ddim_invert(prior, x0, t, PriorCondition("p"), t)
    deviation = exact - float(acp[t].sqrt()) * mu
    rel = float((inv.latents - exact).norm() / deviation.norm())
    assert rel < 0.1, rel  # first-order DDIM on the 1000-step grid: a few per cent off the exact flow
    # the implied noise is a deterministic function of x0, not N(0, I) noise
    assert torch.allclose(inv.noise, (inv.latents - float(acp[t].sqrt()) * x0) / float((1 - acp[t]).sqrt()))


def test_msd_random_noise_equals_closed_form_and_points_to_the_target():
    g, mu_d, mu_s, prior = _setup()
    acp, s, t = ddim_alphas_cumprod(), 0.1, 500
    z_d = (mu_s + 0.3 * torch.randn(SHAPE, generator=g)).requires_grad_(True)
    z_s = mu_s.clone()
    cfg = GuidanceConfig(prompt="p", noise="random", static_branch="lora", cfg_scale=1.0)
    out = compute_guidance(prior, cfg, z_d, z_s, t, cameras=None, generator=g)
    a = float(acp[t])
    sigma2 = a * s**2 + 1 - a
    # the shared noise cancels: ε_d − ε_s = √(1−ᾱ)√ᾱ [(z_d − μ_d) − (z_s − μ_s)] / σ_t²
    analytic = (1 - a) * ((1 - a) * a) ** 0.5 / sigma2 * ((z_d.detach() - mu_d) - (z_s - mu_s))
    assert out.weight == pytest.approx(1 - a)
    assert torch.allclose(out.grad, analytic, atol=1e-5, rtol=1e-4)
    out.loss.backward()
    assert torch.allclose(z_d.grad, analytic / SHAPE[0], atol=1e-6, rtol=1e-4)
    # a gradient step moves the dynamic latents towards μ_d (with z_s = μ_s)
    before = float((z_d.detach() - mu_d).norm())
    after = float((z_d.detach() - 0.5 * z_d.grad - mu_d).norm())
    assert after < before


@pytest.mark.parametrize("steps", [1, 5, 50])
def test_msd_inversion_direction_is_exact_for_any_step_count(steps):
    """With a Gaussian prior every DDIM step is linear in x − √ᾱ μ with one scalar gain, shared by
    both branches, so MSD's direction is (z_d − √ᾱ₀ μ_d) − (z_s − √ᾱ₀ μ_s) however few steps the
    inversion takes; only the length depends on the step count (and tends to the exact flow's)."""
    g, mu_d, mu_s, prior = _setup()
    acp, t = ddim_alphas_cumprod(), 600
    z_d = mu_d + 0.2 * torch.randn(SHAPE, generator=g)
    z_s = mu_s + 0.05 * torch.randn(SHAPE, generator=g)
    cfg = GuidanceConfig(prompt="p", noise="inversion", inversion_steps=steps, cfg_scale=1.0)
    out = compute_guidance(prior, cfg, z_d.requires_grad_(True), z_s, t, cameras=None, generator=g)
    a0 = float(acp[0].sqrt())
    direction = (z_d.detach() - a0 * mu_d) - (z_s - a0 * mu_s)
    cos = float(torch.nn.functional.cosine_similarity(out.grad.flatten(), direction.flatten(), dim=0))
    assert cos > 0.9999, cos


def test_msd_static_branch_cancels_a_shared_appearance_bias():
    """A bias both distributions share drops out of MSD but not out of SDS."""
    g, mu_d, mu_s, _ = _setup()
    biased = FixedGaussianPrior(mu_d, mu_s, sigma=0.1, text_leak=0.0, appearance_bias=0.3)
    exact = FixedGaussianPrior(mu_d, mu_s, sigma=0.1, text_leak=0.0)
    z_d, z_s = mu_d.clone().requires_grad_(True), mu_s.clone()
    msd = GuidanceConfig(prompt="p", noise="random", cfg_scale=1.0)
    sds = dataclasses.replace(msd, static_branch="none")
    gm_b = compute_guidance(biased, msd, z_d, z_s, 400, None, torch.Generator().manual_seed(1)).grad
    gm_e = compute_guidance(exact, msd, z_d, z_s, 400, None, torch.Generator().manual_seed(1)).grad
    gs_b = compute_guidance(biased, sds, z_d, z_s, 400, None, torch.Generator().manual_seed(1)).grad
    gs_e = compute_guidance(exact, sds, z_d, z_s, 400, None, torch.Generator().manual_seed(1)).grad
    assert torch.allclose(gm_b, gm_e, atol=1e-5)
    assert float((gs_b - gs_e).abs().mean()) > 0.01


def test_sds_random_noise_with_cfg_equals_closed_form():
    g, mu_d, mu_s, prior = _setup()
    acp, t, w_cfg = ddim_alphas_cumprod(), 300, 7.5
    z = (mu_d + 0.2 * torch.randn(SHAPE, generator=g)).requires_grad_(True)
    cfg = GuidanceConfig(prompt="p", noise="random", static_branch="none", cfg_scale=w_cfg)
    g_copy = g.clone_state() if hasattr(g, "clone_state") else torch.Generator().set_state(g.get_state())
    out = compute_guidance(prior, cfg, z, None, t, None, g)
    noise = torch.randn(SHAPE, generator=g_copy)
    a = acp[t]
    x_t = a.sqrt().float() * z.detach() + (1 - a).sqrt().float() * noise
    tt = torch.full((SHAPE[0],), t)
    e_c = gaussian_eps(x_t, mu_d, acp[tt], 0.1)
    e_u = gaussian_eps(x_t, torch.zeros_like(x_t), acp[tt], 1.0)
    analytic = weight(cfg, acp, t) * (e_u + w_cfg * (e_c - e_u) - noise)
    assert torch.allclose(out.grad, analytic, atol=1e-5, rtol=1e-4)


def test_msd_refuses_no_static_branch_and_bad_switches():
    with pytest.raises(ValueError, match="static_branch 'off'"):
        GuidanceConfig(static_branch="off")
    with pytest.raises(ValueError, match="noise 'gaussian'"):
        GuidanceConfig(noise="gaussian")
    with pytest.raises(ValueError, match="t_min 0.9, t_max 0.5"):
        GuidanceConfig(t_min=0.9, t_max=0.5)
    _, mu_d, mu_s, prior = _setup()
    from animus3d_train.guidance import msd_guidance

    with pytest.raises(ValueError, match="MSD needs a static branch"):
        msd_guidance(prior, GuidanceConfig(static_branch="none"), mu_d, mu_s, 10, None, torch.Generator())


def test_inversion_stride_takes_fewer_steps_at_small_t():
    from animus3d_train.config import GuidanceConfig

    fixed = GuidanceConfig(inversion_steps=5)
    adaptive = GuidanceConfig(inversion_steps=5, inversion_stride=200)
    assert [fixed.inversion_steps_at(t) for t in (980, 500, 50)] == [5, 5, 5]
    assert [adaptive.inversion_steps_at(t) for t in (980, 801, 800, 500, 200, 50, 1)] == [5, 5, 4, 3, 1, 1, 1]
    with pytest.raises(ValueError, match="inversion_stride -1: must be an integer ≥ 0"):
        GuidanceConfig(inversion_stride=-1)


def test_msd_with_an_inversion_stride_calls_the_prior_fewer_times():
    from animus3d_train.guidance import msd_guidance

    mu_d, mu_s = torch.zeros(1, 3, 2, 4, 4), torch.ones(1, 3, 2, 4, 4)
    prior = FixedGaussianPrior(mu_d, mu_s, sigma=0.1, text_leak=0.0)
    calls = []
    original = prior.eps_many
    prior.eps_many = lambda requests: calls.append(len(requests)) or original(requests)
    z = torch.rand(1, 3, 2, 4, 4)
    for stride, expected in ((0, [2] * 5 + [2]), (200, [2, 2, 2])):
        calls.clear()
        cfg = GuidanceConfig(inversion_steps=5, inversion_stride=stride, cfg_scale=1.0)
        msd_guidance(prior, cfg, z, z, 300, None, torch.Generator())
        assert calls == expected  # both branches in every call: inversion steps, then the final pair
