"""Known ground-truth motions, for the reference prior, the tests and the demo.

Each motion is a pure function ``(means [N, 3], u, up [3]) -> offsets [N, 3]`` of the canonical
positions and the clip phase ``u = (t − t0) / (t1 − t0)`` in [0, 1]; every motion is zero at
``u = 0``, so frame 0 is the canonical object. ``up`` is the unit up vector of the object's
coordinate frame (``−y`` for COLMAP's RDF, see :func:`up_vector`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch

from animus3d_io.frame import CoordinateFrame, as_frame

GroundTruthMotion = Callable[[torch.Tensor, float, torch.Tensor], torch.Tensor]


def up_vector(frame: CoordinateFrame | str) -> torch.Tensor:
    """The unit up vector ``[3]`` of a viewer-centric frame (``"RDF"`` → (0, −1, 0))."""
    code = as_frame(frame).code
    for axis, letter in enumerate(code):
        if letter in "UD":
            v = torch.zeros(3, dtype=torch.float32)
            v[axis] = 1.0 if letter == "U" else -1.0
            return v
    raise ValueError(f"frame {code!r}: has no up/down axis")


def _heights(means: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """``[N]`` height above the lowest point along ``up``, scaled to [0, 1]."""
    h = means @ up.to(means)
    span = (h.max() - h.min()).clamp_min(1e-8)
    return (h - h.min()) / span


def _horizontal(up: torch.Tensor) -> torch.Tensor:
    """A unit vector perpendicular to ``up`` (the first coordinate axis that is not ``up``)."""
    for axis in range(3):
        e = torch.zeros(3, dtype=up.dtype, device=up.device)
        e[axis] = 1.0
        e = e - (e @ up) * up
        if float(e.norm()) > 0.5:
            return e / e.norm()
    raise ValueError(f"up vector {up.tolist()}: cannot find a horizontal axis")


def sway(means: torch.Tensor, u: float, up: torch.Tensor, amplitude: float = 0.5) -> torch.Tensor:
    """Rotation about the vertical axis through the centroid, growing linearly with height.

    A splat at relative height ``h`` in [0, 1] turns by ``amplitude · h · sin(2π u)`` radians:
    the feet stay, the top swings one full period over the clip.

    Args:
        means: ``[N, 3]`` canonical positions.
        u: clip phase in [0, 1].
        up: ``[3]`` unit up vector.
        amplitude: the angle at the top, radians.

    Returns:
        ``[N, 3]`` offsets.
    """
    up = up.to(means)
    centre = means.mean(dim=0)
    rel = means - centre
    angle = amplitude * _heights(means, up) * math.sin(2.0 * math.pi * u)
    cos, sin = torch.cos(angle)[:, None], torch.sin(angle)[:, None]
    k = up[None, :].expand_as(rel)
    # Rodrigues: R v = v cosθ + (k × v) sinθ + k (k·v)(1 − cosθ)
    rotated = rel * cos + torch.cross(k, rel, dim=1) * sin + k * (rel @ up)[:, None] * (1.0 - cos)
    return rotated - rel


def translate(means: torch.Tensor, u: float, up: torch.Tensor, amplitude: float = 0.2) -> torch.Tensor:
    """The whole object slides ``amplitude · u`` along a horizontal axis (rigid)."""
    direction = _horizontal(up.to(means))
    return (amplitude * u) * direction[None, :].expand_as(means)


def hop(means: torch.Tensor, u: float, up: torch.Tensor, amplitude: float = 0.15) -> torch.Tensor:
    """The whole object rises ``amplitude · sin(π u)`` along ``up`` and lands again (rigid)."""
    return (amplitude * math.sin(math.pi * u)) * up.to(means)[None, :].expand_as(means)


MOTIONS: dict[str, GroundTruthMotion] = {"sway": sway, "translate": translate, "hop": hop}
"""Name -> ground-truth motion, as ``animus3d animate --motion NAME`` selects it."""


def motion_by_name(name: str) -> GroundTruthMotion:
    """The motion called ``name``; raises ValueError listing the known names."""
    try:
        return MOTIONS[name]
    except KeyError:
        raise ValueError(f"unknown ground-truth motion {name!r}; known: {', '.join(MOTIONS)}") from None


def motion_offsets(
    motion: GroundTruthMotion, means: torch.Tensor, phases: torch.Tensor, up: torch.Tensor
) -> torch.Tensor:
    """Offsets of every frame.

    Args:
        motion: a ground-truth motion.
        means: ``[N, 3]`` canonical positions.
        phases: ``[T]`` clip phases in [0, 1].
        up: ``[3]`` unit up vector.

    Returns:
        ``[T, N, 3]`` offsets.
    """
    return torch.stack([motion(means, float(u), up) for u in phases.tolist()])
