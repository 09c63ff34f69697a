"""The gsplat backend: the same splats and cameras, rasterised by gsplat's CUDA kernels.

gsplat is imported only when this backend is used, and only on a CUDA device: gsplat has no CPU
rasterizer (its kernels are compiled for CUDA on first use). On a CPU use ``backend="torch"``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from animus3d_io.errors import Animus3DError, MissingDependencyError

from .torch_ref import ReferenceRasterConfig
from .types import Cameras, RenderOutput, SplatTensors


class BackendUnavailableError(Animus3DError, RuntimeError):
    """The requested rendering backend cannot run here (e.g. gsplat without a CUDA device)."""


def _import_rasterization():  # noqa: ANN202 - returns gsplat's function
    try:
        from gsplat import rasterization
    except ImportError as exc:
        raise MissingDependencyError(
            f"render backend 'gsplat': the gsplat package could not be imported ({exc}); "
            "install it with `pip install gsplat` (or `pip install 'animus3d[cuda]'`) on a machine "
            "with CUDA, or render with backend='torch'"
        ) from exc
    return rasterization


def render_gsplat(
    splats: SplatTensors,
    cameras: Cameras,
    background: Tensor,
    sh_degree: int | None = None,
    config: ReferenceRasterConfig | None = None,
) -> RenderOutput:
    """Render every frame from every camera with ``gsplat.rasterization`` (classic mode, unpacked).

    The near/far planes and eps2d come from ``config`` (gsplat's own defaults when None), so the
    two backends are called with the same settings. gsplat's α clamp (0.999), 1/255 skip and
    1e-4 transmittance stop are fixed in its kernels; the reference uses the same numbers.

    Args:
        splats: T frames of N splats, float32, on a CUDA device.
        cameras: B cameras (moved to the splats' device and dtype).
        background: ``[3]``.
        sh_degree: SH degree to evaluate; None = the degree ``splats.sh`` holds.
        config: supplies ``near_plane``, ``far_plane`` and ``eps2d``.

    Returns:
        ``RenderOutput(images [B, T, H, W, 3], alpha [B, T, H, W])``.

    Raises:
        BackendUnavailableError: the splats are not on a CUDA device, or are not float32.
        MissingDependencyError: gsplat is not installed.
    """
    if splats.device.type != "cuda":
        raise BackendUnavailableError(
            f"render backend 'gsplat': the splats are on device '{splats.device}', but gsplat needs "
            "CUDA (it has no CPU rasterizer); render with backend='torch' (the pure-torch reference "
            "rasterizer) on a CPU"
        )
    if splats.dtype != torch.float32:
        raise BackendUnavailableError(
            f"render backend 'gsplat': splats of dtype {splats.dtype}: gsplat's kernels take float32; "
            "cast with splats.to(dtype=torch.float32) or use backend='torch'"
        )
    rasterization = _import_rasterization()
    config = config or ReferenceRasterConfig()
    degree = splats.sh_degree if sh_degree is None else int(sh_degree)
    cameras = cameras.to(device=splats.device, dtype=splats.dtype)
    bsz = cameras.count
    backgrounds = background.to(device=splats.device, dtype=splats.dtype).reshape(1, 3).expand(bsz, 3).contiguous()
    sh = splats.sh[:, : (degree + 1) ** 2].contiguous()
    images, alphas = [], []
    for t in range(splats.num_frames):
        rgb, alpha, _meta = rasterization(
            means=splats.means[t],
            quats=splats.quats[t],
            scales=splats.scales[t],
            opacities=splats.opacities[t],
            colors=sh,
            viewmats=cameras.viewmats,
            Ks=cameras.Ks,
            width=cameras.width,
            height=cameras.height,
            near_plane=config.near_plane,
            far_plane=config.far_plane,
            eps2d=config.eps2d,
            sh_degree=degree,
            packed=False,
            backgrounds=backgrounds,
            render_mode="RGB",
            rasterize_mode="classic",
        )
        images.append(rgb)  # [B,H,W,3]
        alphas.append(alpha[..., 0])  # [B,H,W]
    return RenderOutput(images=torch.stack(images, dim=1), alpha=torch.stack(alphas, dim=1))
