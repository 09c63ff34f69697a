"""Tensors the renderer takes and gives: splats over time, cameras, and the rendered output."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from animus3d_io.splats import Splats


def _check_shape(name: str, tensor: Tensor, shape: tuple[int | None, ...]) -> None:
    """Raise ValueError naming ``name`` unless ``tensor`` has ``shape`` (None = any size)."""
    if not isinstance(tensor, Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(tensor).__name__}")
    ok = tensor.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, tensor.shape))
    if not ok:
        want = "[" + ", ".join("*" if s is None else str(s) for s in shape) + "]"
        raise ValueError(f"{name}: shape {tuple(tensor.shape)}: expected {want}")


def sh_degree_of(count: int) -> int:
    """The SH degree d with (d+1)² == ``count`` for d in 0..3, else ValueError."""
    for d in range(4):
        if (d + 1) ** 2 == count:
            return d
    raise ValueError(f"sh: {count} coefficients per channel: must be 1, 4, 9 or 16 (degree 0..3)")


@dataclass(frozen=True, eq=False)
class SplatTensors:
    """N splats over T frames, as torch tensors with activated (linear) values.

    Attributes:
        means: ``[T, N, 3]`` centres per frame.
        quats: ``[T, N, 4]`` unit quaternions (w, x, y, z) per frame.
        scales: ``[T, N, 3]`` linear standard deviations σ per frame.
        opacities: ``[T, N]`` linear α in [0, 1] per frame.
        sh: ``[N, K, 3]`` SH coefficients (3DGS order and DC convention), shared over time.
    """

    means: Tensor
    quats: Tensor
    scales: Tensor
    opacities: Tensor
    sh: Tensor

    def __post_init__(self) -> None:
        _check_shape("splats.means", self.means, (None, None, 3))
        t, n = int(self.means.shape[0]), int(self.means.shape[1])
        _check_shape("splats.quats", self.quats, (t, n, 4))
        _check_shape("splats.scales", self.scales, (t, n, 3))
        _check_shape("splats.opacities", self.opacities, (t, n))
        _check_shape("splats.sh", self.sh, (n, None, 3))
        sh_degree_of(int(self.sh.shape[1]))
        devices = {x.device for x in (self.means, self.quats, self.scales, self.opacities, self.sh)}
        if len(devices) != 1:
            raise ValueError(f"splats: tensors on several devices {sorted(map(str, devices))}: move them to one")

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.means.shape[0])

    @property
    def count(self) -> int:
        """N."""
        return int(self.means.shape[1])

    @property
    def sh_degree(self) -> int:
        """The SH degree that ``sh`` holds (0..3)."""
        return sh_degree_of(int(self.sh.shape[1]))

    @property
    def device(self) -> torch.device:
        """The device every tensor lives on."""
        return self.means.device

    @property
    def dtype(self) -> torch.dtype:
        """The floating-point type of ``means``."""
        return self.means.dtype

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> SplatTensors:
        """A copy on ``device`` and/or of floating type ``dtype`` (autograd-tracked)."""
        conv = lambda x: x.to(device=device, dtype=dtype)  # noqa: E731
        return SplatTensors(conv(self.means), conv(self.quats), conv(self.scales), conv(self.opacities), conv(self.sh))

    def frame(self, t: int) -> SplatTensors:
        """Frame ``t`` alone, as a T=1 SplatTensors."""
        sl = slice(t, t + 1) if t != -1 else slice(-1, None)
        return SplatTensors(self.means[sl], self.quats[sl], self.scales[sl], self.opacities[sl], self.sh)

    @staticmethod
    def static(means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, sh: Tensor) -> SplatTensors:
        """One frame (T=1) from per-splat tensors.

        Args:
            means: ``[N, 3]``.
            quats: ``[N, 4]`` (w, x, y, z).
            scales: ``[N, 3]`` linear σ.
            opacities: ``[N]`` linear α.
            sh: ``[N, K, 3]``.
        """
        return SplatTensors(means[None], quats[None], scales[None], opacities[None], sh)

    @staticmethod
    def from_splats(
        splats: Splats, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
    ) -> SplatTensors:
        """The canonical :class:`animus3d_io.Splats` as a static (T=1) SplatTensors on ``device``."""
        conv = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)  # noqa: E731
        return SplatTensors.static(
            conv(splats.means), conv(splats.quats), conv(splats.scales), conv(splats.opacities), conv(splats.sh)
        )


@dataclass(frozen=True, eq=False)
class Cameras:
    """B pinhole cameras in the OpenCV convention.

    Attributes:
        viewmats: ``[B, 4, 4]`` world→camera matrices; camera axes are x right, y down, z forward
            (the camera looks along +z), so ``p_cam = R @ p_world + t``.
        Ks: ``[B, 3, 3]`` pixel intrinsics ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; pixel (i, j)
            (row i, column j) covers ``[j, j+1) × [i, i+1)`` and its centre is ``(j + 0.5, i + 0.5)``.
        width: image width W in pixels.
        height: image height H in pixels.
    """

    viewmats: Tensor
    Ks: Tensor
    width: int
    height: int

    def __post_init__(self) -> None:
        _check_shape("cameras.viewmats", self.viewmats, (None, 4, 4))
        _check_shape("cameras.Ks", self.Ks, (int(self.viewmats.shape[0]), 3, 3))
        for name in ("width", "height"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"cameras.{name}: value {value!r}: must be a positive integer")
            object.__setattr__(self, name, int(value))
        if self.viewmats.device != self.Ks.device:
            raise ValueError(f"cameras: viewmats on {self.viewmats.device} but Ks on {self.Ks.device}")

    @property
    def count(self) -> int:
        """B."""
        return int(self.viewmats.shape[0])

    def __len__(self) -> int:
        return self.count

    @property
    def centres(self) -> Tensor:
        """``[B, 3]`` camera centres in world coordinates, ``-Rᵀ t``."""
        rot = self.viewmats[:, :3, :3]
        return -torch.einsum("bji,bj->bi", rot, self.viewmats[:, :3, 3])

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> Cameras:
        """A copy on ``device`` and/or of floating type ``dtype``."""
        viewmats = self.viewmats.to(device=device, dtype=dtype)
        return Cameras(viewmats, self.Ks.to(device=device, dtype=dtype), self.width, self.height)

    def select(self, index: int | slice | Tensor) -> Cameras:
        """The cameras picked by ``index`` (an int keeps the batch dimension)."""
        if isinstance(index, int):
            index = slice(index, index + 1) if index != -1 else slice(-1, None)
        return Cameras(self.viewmats[index], self.Ks[index], self.width, self.height)


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """What :func:`animus3d_train.render.render` returns.

    Attributes:
        images: ``[B, T, H, W, 3]`` colour composited over the background; camera b sees frame t.
        alpha: ``[B, T, H, W]`` accumulated opacity Σ wᵢ (0 where no splat covers the pixel); the
            background enters ``images`` with weight ``1 − alpha``.
    """

    images: Tensor
    alpha: Tensor
