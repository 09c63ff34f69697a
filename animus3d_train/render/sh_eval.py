"""Real spherical harmonics, degrees 0..3, in the coefficient order and signs 3DGS uses.

A splat's colour seen along unit direction ``d`` (camera centre → splat mean) is
``Σ_k basis_k(d) · sh[k] + 0.5``, clamped at 0 from below; :func:`sh_to_color` does the whole thing.
The constants are the normalisation factors of the real SH basis and the signs (e.g. −y and −x in
band 1) are those of 3DGS's evaluation, which gsplat shares, so coefficients trained with either
render the same colour here.
"""

from __future__ import annotations

import torch
from torch import Tensor

from animus3d_io.activations import SH_C0
from animus3d_io.transforms.sh_rotation import SH_C1, SH_C2, SH_C3  # one set of constants for both


def sh_basis(degree: int, dirs: Tensor) -> Tensor:
    """The real SH basis evaluated at directions.

    Args:
        degree: 0..3.
        dirs: ``[..., 3]`` directions; they are normalised here (zero vectors give NaN-free zeros
            for the bands above 0).

    Returns:
        ``[..., (degree+1)²]`` basis values in 3DGS order.
    """
    if degree not in (0, 1, 2, 3):
        raise ValueError(f"sh degree {degree!r}: must be 0, 1, 2 or 3")
    norm = torch.linalg.vector_norm(dirs, dim=-1, keepdim=True)
    d = dirs / norm.clamp_min(1e-12)
    x, y, z = d.unbind(-1)
    out = [torch.full_like(x, SH_C0)]
    if degree >= 1:
        out += [-SH_C1 * y, SH_C1 * z, -SH_C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out += [
            SH_C2[0] * x * y,
            SH_C2[1] * y * z,
            SH_C2[2] * (2.0 * zz - xx - yy),
            SH_C2[3] * x * z,
            SH_C2[4] * (xx - yy),
        ]
    if degree >= 3:
        out += [
            SH_C3[0] * y * (3.0 * xx - yy),
            SH_C3[1] * x * y * z,
            SH_C3[2] * y * (4.0 * zz - xx - yy),
            SH_C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
            SH_C3[4] * x * (4.0 * zz - xx - yy),
            SH_C3[5] * z * (xx - yy),
            SH_C3[6] * x * (xx - 3.0 * yy),
        ]
    return torch.stack(out, dim=-1)


def sh_to_color(sh: Tensor, dirs: Tensor, degree: int) -> Tensor:
    """View-dependent RGB of splats, as 3DGS and gsplat compute it.

    Args:
        sh: ``[N, K, 3]`` coefficients with K ≥ (degree+1)²; only the first (degree+1)² are used.
        dirs: ``[..., N, 3]`` view directions, camera centre → splat mean (any length).
        degree: SH degree to evaluate, 0..3.

    Returns:
        ``[..., N, 3]`` colour ``max(Σ basis·sh + 0.5, 0)``.
    """
    k = (degree + 1) ** 2
    if sh.ndim != 3 or sh.shape[-1] != 3 or sh.shape[1] < k:
        raise ValueError(f"sh: shape {tuple(sh.shape)}: expected [N, K>={k}, 3] for degree {degree}")
    basis = sh_basis(degree, dirs)  # [..., N, k]
    rgb = torch.einsum("...nk,nkc->...nc", basis, sh[:, :k])
    return torch.clamp_min(rgb + 0.5, 0.0)
