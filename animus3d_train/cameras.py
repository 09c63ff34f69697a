"""Orbit cameras around a normalised object.

Training renders the object inside the unit box ``[-0.5, 0.5]³``
(:func:`animus3d_train.unit_box.normalize_to_unit_box`) from cameras on a sphere around it: one
camera per video, fixed over its T frames (:func:`sample_orbit`), and 8 evenly spaced azimuths for
evaluation (:func:`evaluation_orbit`).

Orbit angles are measured about the object's **up** axis: azimuth 0 is the camera on the object's
front side (the side a viewer of the asset stands on, the frame's "B" direction), positive azimuth
moves the camera toward the object's right (counter-clockwise seen from above), and positive
elevation raises the camera above the object, looking down. Cameras use the OpenCV convention
(x right, y down, z forward), and their image "up" is the object's up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import Tensor

from animus3d_io.frame import CoordinateFrame

from .render.types import Cameras
from .unit_box import UNIT_BOX_RADIUS, NormalizeTransform, frame_up_and_front


def _unit(v: Any, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    n = float(np.linalg.norm(a)) if a.shape == (3,) else 0.0
    if a.shape != (3,) or not math.isfinite(n) or n == 0.0:
        raise ValueError(f"OrbitCameraConfig.{name}: value {v!r}: must be a finite non-zero 3-vector")
    return a / n


@dataclass(frozen=True)
class OrbitCameraConfig:
    """Where the orbit cameras are and what they see.

    Our choices (the paper gives none): elevations −10°..30° as in threestudio-style text-to-3D
    work, a full circle of azimuths, a 40° field of view, and a distance at which the object's
    bounding sphere fills ``fill`` of the half field of view, so the object is whole in every view.

    Attributes:
        width: image width in pixels.
        height: image height in pixels.
        fov_degrees: vertical field of view (square pixels, principal point at the image centre).
        azimuth_range: ``(low, high)`` degrees sampled uniformly by :func:`sample_orbit`.
        elevation_range: ``(low, high)`` degrees sampled uniformly, strictly inside (−90, 90).
        evaluation_elevation: elevation of the :func:`evaluation_orbit` cameras, degrees.
        evaluation_azimuth: azimuth of the first evaluation camera, degrees.
        object_radius: radius of a sphere around ``centre`` that holds the object.
        fill: the sphere's angular radius as a fraction of the smaller half field of view (0, 1).
        distance: camera distance from ``centre``; None = derived from object_radius, fov and fill.
        centre: the point the cameras look at.
        up: the object's up direction (the orbit axis), in the object's coordinates.
        front: direction from ``centre`` toward the azimuth-0 camera; it is made perpendicular to
            ``up``; None = any direction perpendicular to ``up``.
    """

    width: int = 256
    height: int = 256
    fov_degrees: float = 40.0
    azimuth_range: tuple[float, float] = (-180.0, 180.0)
    elevation_range: tuple[float, float] = (-10.0, 30.0)
    evaluation_elevation: float = 10.0
    evaluation_azimuth: float = 0.0
    object_radius: float = UNIT_BOX_RADIUS
    fill: float = 0.85
    distance: float | None = None
    centre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    front: tuple[float, float, float] | None = (0.0, 0.0, 1.0)

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ValueError(f"OrbitCameraConfig.{name}: value {v!r}: must be a positive integer")
        if not 0.0 < self.fov_degrees < 180.0:
            raise ValueError(f"OrbitCameraConfig.fov_degrees: value {self.fov_degrees!r}: must be in (0, 180)")
        for name in ("azimuth_range", "elevation_range"):
            lo, hi = (float(x) for x in getattr(self, name))
            if not lo <= hi:
                raise ValueError(f"OrbitCameraConfig.{name}: value {(lo, hi)!r}: low must not exceed high")
            object.__setattr__(self, name, (lo, hi))
        for el in (*self.elevation_range, self.evaluation_elevation):
            if not -90.0 < el < 90.0:
                raise ValueError(f"OrbitCameraConfig: elevation {el!r}: must be strictly inside (-90, 90)")
        if not 0.0 < self.fill < 1.0:
            raise ValueError(f"OrbitCameraConfig.fill: value {self.fill!r}: must be in (0, 1)")
        if not self.object_radius > 0.0:
            raise ValueError(f"OrbitCameraConfig.object_radius: value {self.object_radius!r}: must be positive")
        if self.distance is not None and not self.distance > self.object_radius:
            raise ValueError(
                f"OrbitCameraConfig.distance: value {self.distance!r}: must exceed object_radius {self.object_radius}"
            )
        up = _unit(self.up, "up")
        object.__setattr__(self, "up", tuple(float(v) for v in up))
        object.__setattr__(self, "centre", tuple(float(v) for v in np.asarray(self.centre, np.float64).reshape(3)))
        if self.front is not None:
            f = _unit(self.front, "front")
            if abs(float(f @ up)) > 1.0 - 1e-6:
                raise ValueError(f"OrbitCameraConfig.front: value {self.front!r}: must not be parallel to up {self.up}")
            object.__setattr__(self, "front", tuple(float(v) for v in f))

    def replace(self, **changes: Any) -> OrbitCameraConfig:
        """A copy with some fields replaced."""
        return replace(self, **changes)

    @staticmethod
    def for_frame(frame: CoordinateFrame | str, **changes: Any) -> OrbitCameraConfig:
        """A config whose up and front follow an asset's coordinate frame (e.g. RDF: up is −y)."""
        up, front = frame_up_and_front(frame)
        return OrbitCameraConfig(**{"up": up, "front": front, **changes})

    @staticmethod
    def for_transform(transform: NormalizeTransform, **changes: Any) -> OrbitCameraConfig:
        """A config for an object normalised by ``transform``: its up, front and bounding radius."""
        base = {"up": transform.up, "front": transform.front, "object_radius": transform.bounding_radius}
        return OrbitCameraConfig(**{**base, **changes})

    @property
    def focal(self) -> float:
        """Focal length in pixels, ``(H/2) / tan(fov/2)``, the same in x and y."""
        return 0.5 * self.height / math.tan(math.radians(self.fov_degrees) / 2.0)

    @property
    def camera_distance(self) -> float:
        """``distance``, or the distance at which the bounding sphere fills ``fill`` of the view."""
        if self.distance is not None:
            return float(self.distance)
        half = math.atan(0.5 * min(self.width, self.height) / self.focal)
        return self.object_radius / math.sin(self.fill * half)

    def orbit_basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(up, front, right)`` orthonormal float64 vectors; ``right = up × front``."""
        up = np.asarray(self.up, np.float64)
        if self.front is None:
            seed = np.eye(3)[int(np.argmin(np.abs(up)))]
        else:
            seed = np.asarray(self.front, np.float64)
        front = seed - (seed @ up) * up
        front /= np.linalg.norm(front)
        return up, front, np.cross(up, front)


def look_at(eye: Tensor, target: Tensor, up: Tensor) -> Tensor:
    """World→camera matrices in the OpenCV convention (x right, y down, z toward the target).

    Args:
        eye: ``[B, 3]`` camera centres.
        target: ``[B, 3]`` or ``[3]`` points looked at.
        up: ``[3]`` or ``[B, 3]`` world direction that appears up in the image.

    Returns:
        ``[B, 4, 4]`` viewmats with rows (right, down, forward) and ``t = −R·eye``.
    """
    forward = target - eye
    forward = forward / torch.linalg.vector_norm(forward, dim=-1, keepdim=True)
    right = torch.linalg.cross(forward, up.expand_as(forward), dim=-1)
    norm = torch.linalg.vector_norm(right, dim=-1, keepdim=True)
    if bool((norm < 1e-9).any()):
        raise ValueError("look_at: the viewing direction is parallel to up; choose an elevation inside (-90, 90)")
    right = right / norm
    down = torch.linalg.cross(forward, right, dim=-1)
    rot = torch.stack([right, down, forward], dim=-2)  # [B,3,3]
    view = torch.zeros(eye.shape[:-1] + (4, 4), dtype=eye.dtype, device=eye.device)
    view[..., :3, :3] = rot
    view[..., :3, 3] = -torch.einsum("bij,bj->bi", rot, eye)
    view[..., 3, 3] = 1.0
    return view


def orbit_cameras(
    config: OrbitCameraConfig, azimuths: Tensor, elevations: Tensor, dtype: torch.dtype = torch.float32
) -> Cameras:
    """Cameras at given orbit angles.

    Args:
        config: the orbit.
        azimuths: ``[B]`` degrees about ``config.up`` (0 = front, positive toward the object's right).
        elevations: ``[B]`` degrees above the equator.
        dtype: floating type of the returned matrices.

    Returns:
        B :class:`Cameras` looking at ``config.centre`` from ``config.camera_distance``.
    """
    up, front, right = (torch.as_tensor(v, dtype=torch.float64) for v in config.orbit_basis())
    az = torch.deg2rad(azimuths.to(torch.float64))[:, None]
    el = torch.deg2rad(elevations.to(torch.float64))[:, None]
    centre = torch.as_tensor(config.centre, dtype=torch.float64)
    direction = torch.cos(el) * (torch.cos(az) * front + torch.sin(az) * right) + torch.sin(el) * up
    eye = centre + config.camera_distance * direction
    viewmats = look_at(eye, centre.expand_as(eye), up)
    k = torch.tensor(
        [[config.focal, 0.0, 0.5 * config.width], [0.0, config.focal, 0.5 * config.height], [0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    ks = k.expand(eye.shape[0], 3, 3).clone()
    return Cameras(viewmats.to(dtype), ks.to(dtype), config.width, config.height)


def sample_orbit_angles(
    config: OrbitCameraConfig, generator: torch.Generator | None = None, count: int = 1
) -> tuple[Tensor, Tensor]:
    """``(azimuths [count], elevations [count])`` in degrees, uniform in the configured ranges."""
    u = torch.rand((count, 2), generator=generator, dtype=torch.float64)
    (a0, a1), (e0, e1) = config.azimuth_range, config.elevation_range
    return a0 + (a1 - a0) * u[:, 0], e0 + (e1 - e0) * u[:, 1]


def sample_orbit(config: OrbitCameraConfig, generator: torch.Generator | None = None, count: int = 1) -> Cameras:
    """Random orbit camera(s); one camera (B=1) is what one video uses for all its frames.

    Args:
        config: the orbit.
        generator: a CPU ``torch.Generator`` for reproducible draws (None = torch's global one).
        count: how many cameras B.

    Returns:
        B :class:`Cameras` (float32).
    """
    az, el = sample_orbit_angles(config, generator, count)
    return orbit_cameras(config, az, el)


def evaluation_orbit(config: OrbitCameraConfig, count: int = 8) -> Cameras:
    """``count`` cameras at evenly spaced azimuths (360°/count apart, from ``evaluation_azimuth``),
    all at ``evaluation_elevation``, as the paper's CLIP evaluation uses (8 views)."""
    if count < 1:
        raise ValueError(f"evaluation_orbit: count {count!r}: must be >= 1")
    az = config.evaluation_azimuth + 360.0 * torch.arange(count, dtype=torch.float64) / count
    el = torch.full((count,), config.evaluation_elevation, dtype=torch.float64)
    return orbit_cameras(config, az, el)
