"""Differentiable Gaussian-splat rendering: a pure-torch reference and a gsplat (CUDA) backend.

Both backends take the same :class:`SplatTensors` (T frames of N splats) and :class:`Cameras`
(B OpenCV-convention pinhole cameras) and return ``images [B, T, H, W, 3]`` and
``alpha [B, T, H, W]``: every camera sees every frame. Conventions are in ``docs/renderer.md``.
"""

from __future__ import annotations

from torch import Tensor

from .gsplat_backend import BackendUnavailableError, render_gsplat
from .sh_eval import sh_basis, sh_to_color
from .torch_ref import ReferenceRasterConfig, render_torch
from .types import Cameras, RenderOutput, SplatTensors

BACKENDS = ("torch", "gsplat")


def render(
    splats: SplatTensors,
    cameras: Cameras,
    background: Tensor,
    backend: str = "torch",
    sh_degree: int | None = None,
    config: ReferenceRasterConfig | None = None,
) -> RenderOutput:
    """Render every frame of ``splats`` from every camera.

    Args:
        splats: ``means [T, N, 3]``, ``quats [T, N, 4]``, ``scales [T, N, 3]``,
            ``opacities [T, N]``, ``sh [N, K, 3]``.
        cameras: ``viewmats [B, 4, 4]`` (world→camera, OpenCV), ``Ks [B, 3, 3]``, width, height.
        background: ``[3]`` colour seen where no splat covers a pixel.
        backend: ``"torch"`` (reference; CPU or CUDA) or ``"gsplat"`` (CUDA only).
        sh_degree: SH degree to evaluate; None = every band ``splats.sh`` holds.
        config: rasterizer settings shared by both backends (defaults = gsplat's).

    Returns:
        ``RenderOutput`` with ``images [B, T, H, W, 3]`` and ``alpha [B, T, H, W]``.
    """
    if tuple(background.shape) != (3,):
        raise ValueError(f"background: shape {tuple(background.shape)}: expected [3]")
    if sh_degree is not None and not 0 <= int(sh_degree) <= splats.sh_degree:
        raise ValueError(
            f"sh_degree {sh_degree!r}: must be between 0 and {splats.sh_degree}, the degree splats.sh holds"
        )
    if backend == "torch":
        return render_torch(splats, cameras, background, sh_degree=sh_degree, config=config)
    if backend == "gsplat":
        return render_gsplat(splats, cameras, background, sh_degree=sh_degree, config=config)
    raise ValueError(f"render backend {backend!r}: must be one of {', '.join(BACKENDS)}")


__all__ = [
    "BACKENDS",
    "BackendUnavailableError",
    "Cameras",
    "ReferenceRasterConfig",
    "RenderOutput",
    "SplatTensors",
    "render",
    "render_gsplat",
    "render_torch",
    "sh_basis",
    "sh_to_color",
]
