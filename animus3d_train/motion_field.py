"""The motion field as a torch module: the trainable twin of :class:`animus3d_io.field.MotionField`.

Same config, same array names, same numbers: ``TorchMotionField.from_field(f)`` evaluates as
:func:`animus3d_io.field.evaluate` does (a test holds them equal to 1e-5), and ``to_field()``
returns arrays any torch-free Python can evaluate and bake.

Sampling uses ``torch.nn.functional.grid_sample(mode="bilinear", align_corners=True,
padding_mode="border")`` after clamping the normalised coordinates to [−1, 1]: coordinate −1 is
the centre of texel 0 and +1 the centre of texel R − 1, exactly as the numpy evaluator.
Time is normalised as ``τ = 2 (t − t0) / (t1 − t0) − 1`` and clamped to [−1, 1].
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from animus3d_io.field import PLANES, MotionField, MotionFieldConfig
from animus3d_io.field.model import SPACE_PLANE_INIT, TIME_PLANE_INIT

ALIGN_CORNERS = True
QUAT_NORM_EPS = 1e-12


@dataclass
class MotionOffsets:
    """Raw head outputs for N splats at T times.

    Attributes:
        dmeans: ``[T, N, 3]`` position offsets (added).
        dquats: ``[T, N, 4]`` quaternion offsets, added then normalised (zeros without a ``drot`` head).
        dscales: ``[T, N, 3]`` log-σ offsets, or None.
        dopacities: ``[T, N]`` logit-α offsets, or None.
    """

    dmeans: Tensor
    dquats: Tensor
    dscales: Tensor | None = None
    dopacities: Tensor | None = None


def _sample(plane: Tensor, coord_a: Tensor, coord_b: Tensor) -> Tensor:
    """Bilinear samples of a ``[F, R_a, R_b]`` plane at ``[…]`` coordinates; returns ``[…, F]``.

    grid_sample's grid x indexes the last axis (b) and y the one before (a).
    """
    shape = coord_a.shape
    grid = torch.stack((coord_b.reshape(1, 1, -1), coord_a.reshape(1, 1, -1)), dim=-1)  # [1, 1, M, 2]
    out = F.grid_sample(plane[None], grid, mode="bilinear", padding_mode="border", align_corners=ALIGN_CORNERS)
    return out[0, :, 0].transpose(0, 1).reshape(*shape, plane.shape[0])


class TorchMotionField(nn.Module):
    """A HexPlane motion field (see ``docs/motion_field.md``).

    Args:
        config: the field's configuration; new parameters follow
            :meth:`animus3d_io.field.MotionField.initial`'s rules (spatial planes
            U(0.1, 0.5), time planes 1, PyTorch-default hidden layers, zero last head layers),
            so a new module is the identity motion.

    Parameter names map one to one to array names: ``planes.{l}.plane_{ab}`` ↔
    ``level{l}.plane_{ab}``, ``trunk.{k}.*`` ↔ ``mlp.trunk.{k}.*``, ``heads.{h}.{k}.*`` ↔
    ``head.{h}.{k}.*`` (see :meth:`named_field_arrays`).
    """

    def __init__(self, config: MotionFieldConfig):
        super().__init__()
        self.config = config
        shapes = config.array_shapes()
        self.planes = nn.ModuleList()
        for level in range(config.grid.levels):
            self.planes.append(
                nn.ParameterDict(
                    {f"plane_{p}": nn.Parameter(torch.empty(shapes[f"level{level}.plane_{p}"])) for p, _, _ in PLANES}
                )
            )
        self.trunk = nn.ModuleList()
        width = config.grid.output_features
        for _ in range(config.mlp.trunk_depth):
            self.trunk.append(nn.Linear(width, config.mlp.trunk_width))
            width = config.mlp.trunk_width
        self.heads = nn.ModuleDict()
        for head in config.heads:
            layers = nn.ModuleList()
            w_in = width
            for k in range(config.mlp.head_depth):
                w_out = head.size if k == config.mlp.head_depth - 1 else config.mlp.head_width
                layers.append(nn.Linear(w_in, w_out))
                w_in = w_out
            self.heads[head.name] = layers
        lo = np.asarray(config.bounds_min, np.float32)
        scale = 2.0 / (np.asarray(config.bounds_max, np.float64) - np.asarray(config.bounds_min, np.float64))
        self.register_buffer("bounds_lo", torch.from_numpy(lo), persistent=False)
        self.register_buffer("bounds_scale", torch.from_numpy(scale.astype(np.float32)), persistent=False)
        self.reset_parameters()

    # ------------------------------------------------------------------ names and parameters
    def named_field_arrays(self) -> Iterator[tuple[str, nn.Parameter]]:
        """``(array name, parameter)`` pairs in the config's storage order."""
        cfg = self.config
        for level in range(cfg.grid.levels):
            for p, _, _ in PLANES:
                yield f"level{level}.plane_{p}", self.planes[level][f"plane_{p}"]
        for k, layer in enumerate(self.trunk):
            yield f"mlp.trunk.{k}.weight", layer.weight
            yield f"mlp.trunk.{k}.bias", layer.bias
        for name, layers in self.heads.items():
            for k, layer in enumerate(layers):
                yield f"head.{name}.{k}.weight", layer.weight
                yield f"head.{name}.{k}.bias", layer.bias

    def grid_parameters(self) -> list[nn.Parameter]:
        """The plane parameters (4D-GS trains them at ~1e-3)."""
        return [p for level in self.planes for p in level.values()]

    def mlp_parameters(self) -> list[nn.Parameter]:
        """The decoder parameters (4D-GS trains them at ~1e-4)."""
        return list(self.trunk.parameters()) + list(self.heads.parameters())

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """Re-initialise as an identity field (see the class docstring)."""
        for level in self.planes:
            for key, p in level.items():
                if key.endswith("t"):
                    p.fill_(TIME_PLANE_INIT)
                else:
                    p.uniform_(*SPACE_PLANE_INIT)
        for layer in self.trunk:
            layer.reset_parameters()
        for layers in self.heads.values():
            for layer in layers:
                layer.reset_parameters()
            layers[-1].weight.zero_()
            layers[-1].bias.zero_()

    # ------------------------------------------------------------------ conversion
    @staticmethod
    def from_field(field: MotionField) -> TorchMotionField:
        """A module holding a copy of ``field``'s arrays (float32, CPU)."""
        module = TorchMotionField(field.config)
        with torch.no_grad():
            for name, param in module.named_field_arrays():
                param.copy_(torch.from_numpy(np.array(field.arrays[name])))
        return module

    def to_field(self) -> MotionField:
        """The current parameters as a torch-free :class:`MotionField` (float32 copies)."""
        arrays = {name: p.detach().to("cpu", torch.float32).numpy().copy() for name, p in self.named_field_arrays()}
        return MotionField(self.config, arrays)

    # ------------------------------------------------------------------ evaluation
    def normalised_time(self, times: Tensor) -> Tensor:
        """``[T]`` seconds → τ = 2 (t − t0)/(t1 − t0) − 1, clamped to [−1, 1] (computed in float64)."""
        t0, t1 = self.config.time_range
        tau = 2.0 * (times.to(torch.float64) - t0) / (t1 - t0) - 1.0
        return tau.clamp(-1.0, 1.0)

    def features(self, means: Tensor, times: Tensor) -> Tensor:
        """``[T, N, F·levels]`` HexPlane features of ``means [N, 3]`` at ``times [T]`` seconds."""
        dtype = self.planes[0]["plane_xy"].dtype
        lo, scale = self.bounds_lo.to(dtype), self.bounds_scale.to(dtype)
        u = ((means.to(dtype) - lo) * scale - 1.0).clamp(-1.0, 1.0)  # [N, 3]
        tau = self.normalised_time(times.to(u.device)).to(dtype)  # [T], on the points' device
        n, t = u.shape[0], tau.shape[0]
        coords = [u[:, 0], u[:, 1], u[:, 2]]
        out = []
        for level in self.planes:
            space = None
            timed = None
            for p, a, b in PLANES:
                plane = level[f"plane_{p}"]
                if b == 3:
                    s = _sample(plane, coords[a][None].expand(t, n), tau[:, None].expand(t, n))  # [T, N, F]
                    timed = s if timed is None else timed * s
                else:
                    s = _sample(plane, coords[a], coords[b])  # [N, F]
                    space = s if space is None else space * s
            out.append(space[None] * timed)
        return torch.cat(out, dim=-1)

    def forward(self, means: Tensor, times: Tensor) -> MotionOffsets:
        """Offsets of ``means [N, 3]`` (canonical positions) at ``times [T]`` seconds."""
        h = self.features(means, times)
        for layer in self.trunk:
            h = torch.relu(layer(h))
        outs = {}
        for name, layers in self.heads.items():
            y = h
            for k, layer in enumerate(layers):
                y = layer(y)
                if k < len(layers) - 1:
                    y = torch.relu(y)
            outs[name] = y
        dquats = outs.get("drot")
        if dquats is None:
            dquats = h.new_zeros(h.shape[0], h.shape[1], 4)
        return MotionOffsets(
            dmeans=outs["dpos"],
            dquats=dquats,
            dscales=outs.get("dscale"),
            dopacities=None if "dopacity" not in outs else outs["dopacity"][..., 0],
        )

    def apply(
        self, means: Tensor, quats: Tensor, scales: Tensor, opacities: Tensor, times: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """The splats at ``times [T]``.

        Args:
            means: ``[N, 3]`` canonical positions.
            quats: ``[N, 4]`` canonical unit quaternions (w, x, y, z).
            scales: ``[N, 3]`` linear σ.
            opacities: ``[N]`` linear α.
            times: ``[T]`` seconds.

        Returns:
            ``(means_t [T, N, 3] = x + Δx, quats_t [T, N, 4] = normalize(q + Δq),
            scales_t [T, N, 3] = σ·exp(Δs), opacities_t [T, N] = sigmoid(logit α + Δo))``;
            attributes without a head are the canonical ones expanded over T.
        """
        off = self.forward(means, times)
        t = off.dmeans.shape[0]
        means_t = means[None] + off.dmeans
        quats_t = F.normalize(quats[None] + off.dquats, dim=-1, eps=QUAT_NORM_EPS)
        scales_t = scales[None].expand(t, -1, -1) if off.dscales is None else scales[None] * torch.exp(off.dscales)
        if off.dopacities is None:
            opacities_t = opacities[None].expand(t, -1)
        else:
            tiny = torch.finfo(torch.float32).tiny
            a = opacities.clamp(tiny, 1.0 - torch.finfo(torch.float32).eps / 2)
            opacities_t = torch.sigmoid(torch.log(a) - torch.log1p(-a) + off.dopacities)
        return means_t, quats_t, scales_t, opacities_t
