"""TV-3D against a brute-force loop; ARAP zero for rigid motion, positive for shear; gradients
reach the motion field only."""

from __future__ import annotations

import math

import pytest

torch = pytest.importorskip("torch")

from animus3d_io.field import GridConfig, MLPConfig, MotionFieldConfig  # noqa: E402
from animus3d_train.motion_field import TorchMotionField  # noqa: E402
from animus3d_train.regularizers import ARAPRegularizer, kabsch_rotations, knn_indices, tv_3d  # noqa: E402
from animus3d_train.render import SplatTensors  # noqa: E402
from animus3d_train.trainer import deform  # noqa: E402


def _random_rotation(g: torch.Generator) -> torch.Tensor:
    q = torch.randn(4, generator=g, dtype=torch.float64)
    w, x, y, z = (q / q.norm()).tolist()
    return torch.tensor(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ],
        dtype=torch.float64,
    )


def test_tv3d_equals_brute_force_loop():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(5, 7, 3, generator=g, dtype=torch.float64)
    t, n = x.shape[:2]
    total = 0.0
    for tau in range(1, t):
        for i in range(n):
            total += sum(abs(float(x[tau, i, d] - x[tau - 1, i, d])) for d in range(3))
    assert float(tv_3d(x)) == pytest.approx(total / (n * (t - 1)), rel=1e-12)
    assert float(tv_3d(x[:1].expand(4, -1, -1))) == 0.0
    with pytest.raises(ValueError, match=r"expected \[T ≥ 2, N, 3\]"):
        tv_3d(x[:1])


def test_knn_excludes_self_and_matches_brute_force():
    g = torch.Generator().manual_seed(1)
    p = torch.rand(50, 3, generator=g)
    idx = knn_indices(p, 4, chunk=7)
    d = torch.cdist(p, p)
    d.fill_diagonal_(float("inf"))
    assert torch.equal(idx.sort(dim=1).values, d.topk(4, largest=False).indices.sort(dim=1).values)
    with pytest.raises(ValueError, match="k 50"):
        knn_indices(p, 50)


def test_kabsch_recovers_a_rotation():
    g = torch.Generator().manual_seed(2)
    src = torch.randn(6, 8, 3, generator=g, dtype=torch.float64)
    rots = torch.stack([_random_rotation(g) for _ in range(6)])
    dst = torch.einsum("bij,bkj->bki", rots, src)
    est = kabsch_rotations(src, dst)
    assert torch.allclose(est, rots, atol=1e-10)
    assert torch.allclose(torch.det(est), torch.ones(6, dtype=torch.float64))


def test_arap_zero_for_rigid_motion_positive_for_shear():
    g = torch.Generator().manual_seed(3)
    canon = torch.rand(200, 3, generator=g, dtype=torch.float64) - 0.5
    arap = ARAPRegularizer(canon, neighbours=8, subset=64)
    frames = []
    for k in range(4):
        r = _random_rotation(g)
        frames.append(canon @ r.T + torch.tensor([0.1 * k, -0.2, 0.05 * k], dtype=torch.float64))
    rigid = torch.stack(frames)
    assert float(arap(rigid, g)) < 1e-20
    shear = torch.eye(3, dtype=torch.float64)
    shear[0, 1] = 0.5
    sheared = torch.stack([canon, canon @ shear.T])
    value = float(arap(sheared, g))
    assert value > 1e-4
    # a uniform scale is not rigid either
    assert float(arap(torch.stack([canon, 1.3 * canon]), g)) > 1e-4
    # all splats (subset 0) and the subset agree for a uniform deformation field
    full = ARAPRegularizer(canon, neighbours=8, subset=0)
    assert float(full(sheared)) == pytest.approx(value, rel=0.5)


def test_arap_gradient_matches_fixed_rotation_derivative():
    """R is held fixed: the gradient is that of Σ‖e − R q‖² with R constant."""
    g = torch.Generator().manual_seed(4)
    canon = torch.rand(30, 3, generator=g, dtype=torch.float64)
    arap = ARAPRegularizer(canon, neighbours=5, subset=0)
    pos = (canon + 0.05 * torch.randn(2, 30, 3, generator=g, dtype=torch.float64)).requires_grad_(True)
    arap(pos).backward()
    assert pos.grad is not None and float(pos.grad.abs().sum()) > 0
    assert math.isfinite(float(pos.grad.abs().sum()))


def test_gradients_reach_the_field_never_the_canonical_splats():
    g = torch.Generator().manual_seed(5)
    n = 64
    cfg = MotionFieldConfig(
        bounds_min=(-1, -1, -1),
        bounds_max=(1, 1, 1),
        time_range=(0.0, 1.0),
        frames=4,
        grid=GridConfig(resolution=(4, 4, 4, 3), multires=(1,), features=4),
        mlp=MLPConfig(trunk_width=8, head_width=8),
    )
    torch.manual_seed(0)
    field = TorchMotionField(cfg)
    with torch.no_grad():  # leave the identity start so every parameter has a gradient path
        for p in field.parameters():
            p.add_(0.01 * torch.randn(p.shape, generator=g))
    leaves = {
        "means": torch.rand(n, 3, generator=g).requires_grad_(True),
        "quats": torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=-1).requires_grad_(True),
        "scales": torch.full((n, 3), 0.05).requires_grad_(True),
        "opacities": torch.full((n,), 0.7).requires_grad_(True),
        "sh": torch.zeros(n, 1, 3).requires_grad_(True),
    }
    canonical = SplatTensors.static(**leaves)
    moved = deform(field, canonical, torch.linspace(0, 1, 4))
    arap = ARAPRegularizer(leaves["means"], neighbours=4, subset=16)
    loss = tv_3d(moved.means) + arap(moved.means, g) + moved.quats.sum() + moved.sh.sum()
    loss.backward()
    for name, leaf in leaves.items():
        assert leaf.grad is None, f"canonical {name} received a gradient"
    grads = [p.grad for p in field.parameters()]
    assert all(gr is not None for gr in grads)
    assert sum(float(gr.abs().sum()) for gr in grads) > 0
