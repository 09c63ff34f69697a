"""The unit box that training works in: centre the object and scale it uniformly into
``[-0.5, 0.5]³`` (:func:`normalize_to_unit_box`), and map positions, σ and motions back
(:class:`NormalizeTransform`). It also records the asset's up and front directions, which the orbit
cameras (:mod:`animus3d_train.cameras`) are built around.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from animus3d_io.frame import CoordinateFrame, as_frame
from animus3d_io.motion import BakedMotion
from animus3d_io.splats import Splats

UNIT_BOX_RADIUS = 0.5 * math.sqrt(3.0)
"""Radius of the sphere around ``[-0.5, 0.5]³``: it holds every normalised object."""

_WORLD_UP = np.array([0.0, 1.0, 0.0])
_WORLD_BACK = np.array([0.0, 0.0, 1.0])  # toward the viewer of the asset


def frame_up_and_front(frame: CoordinateFrame | str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """The asset's up direction and front direction (toward its viewer), in its own coordinates.

    Args:
        frame: the asset's :class:`CoordinateFrame` (e.g. ``"RDF"``, whose up is −y).

    Returns:
        ``(up, front)``, two unit 3-vectors: local coordinates of the world "U" and "B" directions.
    """
    axes = as_frame(frame).axes  # column i = world direction of local axis i
    up = axes.T @ _WORLD_UP
    front = axes.T @ _WORLD_BACK
    return tuple(float(v) for v in up), tuple(float(v) for v in front)


def _vec_like(vec: tuple[float, ...], x: Any) -> Any:
    if isinstance(x, Tensor):
        return torch.as_tensor(vec, dtype=x.dtype, device=x.device)
    return np.asarray(vec, dtype=np.float64)


@dataclass(frozen=True)
class NormalizeTransform:
    """The similarity that maps an object into the unit box: ``p_unit = (p − centre) · scale``.

    Attributes:
        centre: the centre of the means' bounding box, in the asset's coordinates.
        scale: 1 / (longest side of that box); 1 when the box has no extent.
        up: the asset's up direction (unchanged by the transform: there is no rotation).
        front: the asset's front direction (toward its viewer).
        bounding_radius: largest distance of a normalised mean from the origin (0.5 ≤ r ≤ √3/2).
    """

    centre: tuple[float, float, float]
    scale: float
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    front: tuple[float, float, float] = (0.0, 0.0, 1.0)
    bounding_radius: float = UNIT_BOX_RADIUS

    # Arrays may be numpy arrays (float64 out) or torch tensors (their own dtype/device).
    def apply_means(self, means: Any) -> Any:
        """``[..., 3]`` positions → unit-box positions."""
        return (means - _vec_like(self.centre, means)) * self.scale

    def inverse_means(self, means: Any) -> Any:
        """``[..., 3]`` unit-box positions → the asset's positions."""
        return means / self.scale + _vec_like(self.centre, means)

    def apply_scales(self, scales: Any) -> Any:
        """``[..., 3]`` linear σ → unit-box σ."""
        return scales * self.scale

    def inverse_scales(self, scales: Any) -> Any:
        """``[..., 3]`` unit-box σ → the asset's σ."""
        return scales / self.scale

    def apply_offsets(self, offsets: Any) -> Any:
        """``[..., 3]`` displacements → unit-box displacements (no translation)."""
        return offsets * self.scale

    def inverse_offsets(self, offsets: Any) -> Any:
        """``[..., 3]`` unit-box displacements → the asset's displacements."""
        return offsets / self.scale

    def apply(self, splats: Splats) -> Splats:
        """The splats in the unit box (means and σ change; rotations, opacity, SH and extras don't)."""
        return splats.replace(
            means=self.apply_means(splats.means.astype(np.float64)),
            scales=self.apply_scales(splats.scales.astype(np.float64)),
        )

    def inverse(self, splats: Splats) -> Splats:
        """Inverse of :meth:`apply`."""
        return splats.replace(
            means=self.inverse_means(splats.means.astype(np.float64)),
            scales=self.inverse_scales(splats.scales.astype(np.float64)),
        )

    def inverse_motion(self, motion: BakedMotion) -> BakedMotion:
        """Baked frames of the normalised object → frames of the original (offsets and σ rescaled)."""
        return _rescaled(motion, 1.0 / self.scale)

    def apply_motion(self, motion: BakedMotion) -> BakedMotion:
        """Baked frames of the original object → frames of the normalised one."""
        return _rescaled(motion, self.scale)

    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict."""
        return {
            "centre": list(self.centre),
            "scale": self.scale,
            "up": list(self.up),
            "front": list(self.front),
            "bounding_radius": self.bounding_radius,
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> NormalizeTransform:
        """Inverse of :meth:`to_json`."""
        return NormalizeTransform(
            centre=tuple(float(v) for v in data["centre"]),
            scale=float(data["scale"]),
            up=tuple(float(v) for v in data.get("up", (0.0, 1.0, 0.0))),
            front=tuple(float(v) for v in data.get("front", (0.0, 0.0, 1.0))),
            bounding_radius=float(data.get("bounding_radius", UNIT_BOX_RADIUS)),
        )


def normalize_to_unit_box(splats: Splats, frame: CoordinateFrame | str = "RDF") -> tuple[Splats, NormalizeTransform]:
    """Centre the object and scale it uniformly so its means fit ``[-0.5, 0.5]³``.

    The box is that of the means (splat extents are not added); its longest side becomes 1.

    Args:
        splats: the canonical splats, in the asset's coordinates.
        frame: the asset's coordinate frame (``asset.metadata.frame``; PLY files default to RDF),
            recorded as the transform's up and front directions for the orbit cameras.

    Returns:
        ``(normalised splats, transform)``; ``transform.inverse`` maps back.

    Raises:
        ValueError: no splats, or a mean that is not finite (its index is named).
    """
    if splats.count == 0:
        raise ValueError("normalize_to_unit_box: the asset has no splats")
    means = splats.means.astype(np.float64)
    bad = ~np.isfinite(means).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"normalize_to_unit_box: splats.means[{i}]: value {means[i].tolist()}: not finite")
    lo, hi = means.min(axis=0), means.max(axis=0)
    extent = float((hi - lo).max())
    scale = 1.0 / extent if extent > 0.0 else 1.0
    centre = 0.5 * (lo + hi)
    up, front = frame_up_and_front(frame)
    radius = float(np.linalg.norm((means - centre) * scale, axis=1).max())
    transform = NormalizeTransform(
        centre=tuple(float(v) for v in centre), scale=scale, up=up, front=front, bounding_radius=max(radius, 0.5)
    )
    return transform.apply(splats), transform


def _rescaled(motion: BakedMotion, factor: float) -> BakedMotion:
    """``motion`` with its offsets and σ multiplied by ``factor`` (float64); times, rotations and α kept."""
    return BakedMotion(
        times=motion.times,
        offsets=motion.offsets.astype(np.float64) * factor,
        quats=motion.quats,
        scales=None if motion.scales is None else motion.scales.astype(np.float64) * factor,
        opacities=motion.opacities,
    )
