"""The motion field as data: :class:`MotionField`, a frozen config plus named float32 arrays.
As an asset's motion it is wrapped by :class:`animus3d_io.field.motion.FieldDrivenMotion`."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import FormatError, Problem
from .config import PLANES, MotionFieldConfig

SPACE_PLANE_INIT = (0.1, 0.5)
"""New fields draw spatial plane features uniformly from this range (as K-Planes and 4D-GS do)."""

TIME_PLANE_INIT = 1.0
"""New fields fill the time planes (xt, yt, zt) with this value, so the product of the six plane
samples does not depend on time and an untrained field is static (as K-Planes and 4D-GS do)."""


class MotionField:
    """A HexPlane motion field: a frozen config plus named float32 arrays.

    Args:
        config: the field's configuration.
        arrays: name -> float32 array, exactly the names and shapes of
            ``config.array_shapes()`` (``level{l}.plane_{xy,…}`` ``[F, R_a, R_b]``,
            ``mlp.trunk.{k}.weight`` ``[out, in]``, ``mlp.trunk.{k}.bias`` ``[out]``,
            ``head.{name}.{k}.weight`` / ``.bias``). They are copied and made read-only.
        source: a file name to put in error messages (readers pass the path).

    Raises:
        FormatError: an array is missing, unexpected, of the wrong shape or dtype, or not
            finite; the message names the array, the shape or the first bad index and value.
    """

    def __init__(self, config: MotionFieldConfig, arrays: Mapping[str, np.ndarray], *, source: str | None = None):
        if not isinstance(config, MotionFieldConfig):
            raise TypeError(f"config must be a MotionFieldConfig, not {type(config).__name__}")
        self.config = config
        self.source = source
        expected = config.array_shapes()
        extra = sorted(set(arrays) - set(expected))
        if extra:
            raise FormatError(
                f"unexpected motion field array (expected only {len(expected)} arrays named "
                f"like {next(iter(expected))!r})",
                path=source,
                attribute=extra[0],
            )
        held: dict[str, np.ndarray] = {}
        for name, shape in expected.items():
            if name not in arrays:
                raise FormatError(
                    f"motion field array missing (shape {list(shape)} expected)", path=source, attribute=name
                )
            a = np.asarray(arrays[name])
            if a.dtype != np.float32:
                raise FormatError(
                    "motion field arrays must be float32", path=source, attribute=name, value=str(a.dtype)
                )
            if tuple(a.shape) != shape:
                raise FormatError(f"shape must be {list(shape)}", path=source, attribute=name, value=list(a.shape))
            bad = ~np.isfinite(a)
            if bad.any():
                idx = tuple(int(i) for i in np.argwhere(bad)[0])
                raise FormatError(f"not finite at index {list(idx)}", path=source, attribute=name, value=float(a[idx]))
            a = np.array(a, dtype=np.float32, order="C", copy=True)
            a.setflags(write=False)
            held[name] = a
        self.arrays: dict[str, np.ndarray] = held
        self._cache: dict[str, Any] = {}

    # ------------------------------------------------------------------ constructors
    @staticmethod
    def initial(config: MotionFieldConfig, seed: int | np.random.Generator = 0) -> MotionField:
        """A new, untrained field: the identity motion.

        Spatial planes are uniform in :data:`SPACE_PLANE_INIT`, time planes are
        :data:`TIME_PLANE_INIT`; hidden linear layers take PyTorch's default
        ``U(−1/√fan_in, 1/√fan_in)`` weights and biases; the last layer of every head is zero,
        so every offset is zero at every time.
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        arrays: dict[str, np.ndarray] = {}
        last = config.mlp.head_depth - 1
        for name, shape in config.array_shapes().items():
            if ".plane_" in name:
                plane = name.rsplit("_", 1)[1]
                if plane.endswith("t"):
                    arrays[name] = np.full(shape, TIME_PLANE_INIT, np.float32)
                else:
                    arrays[name] = rng.uniform(*SPACE_PLANE_INIT, size=shape).astype(np.float32)
            elif name.startswith("head.") and name.split(".")[2] == str(last):
                arrays[name] = np.zeros(shape, np.float32)
            else:
                parts = name.split(".")
                fan_in = config.array_shapes()[".".join(parts[:-1]) + ".weight"][1]
                bound = 1.0 / np.sqrt(fan_in)
                arrays[name] = rng.uniform(-bound, bound, size=shape).astype(np.float32)
        return MotionField(config, arrays)

    # ------------------------------------------------------------------ properties
    @property
    def time_range(self) -> tuple[float, float]:
        """``(t0, t1)`` seconds, mapped to τ ∈ [−1, 1]."""
        return self.config.time_range

    @property
    def nbytes(self) -> int:
        """Bytes held by the arrays."""
        return int(sum(a.nbytes for a in self.arrays.values()))

    @property
    def num_parameters(self) -> int:
        """Number of float32 values."""
        return int(sum(a.size for a in self.arrays.values()))

    def plane(self, level: int, plane: str) -> np.ndarray:
        """``[F, R_a, R_b]`` plane ``plane`` (``"xy"`` … ``"zt"``) of ``level``."""
        return self.arrays[f"level{level}.plane_{plane}"]

    def summary(self) -> dict[str, str]:
        """Lines for ``animus3d info`` (which prefixes each key with ``field``): kind, size, levels,
        decoder, heads, time range, bounds."""
        c, g, m = self.config, self.config.grid, self.config.mlp
        levels = ", ".join("×".join(str(r) for r in g.level_resolution(k)) for k in range(g.levels))
        lo = ", ".join(f"{v:.4g}" for v in c.bounds_min)
        hi = ", ".join(f"{v:.4g}" for v in c.bounds_max)
        return {
            "kind": "HexPlane + MLP (animus3d.motion_field v1)",
            "size": f"{self.num_parameters:,} parameters, {self.nbytes / 2**20:.2f} MiB float32",
            "levels": f"{g.levels}: {levels} (x×y×z×t), {g.features} features per plane; "
            f"planes combined by {g.combine_planes}, levels by {g.combine_levels}",
            "decoder": f"ReLU trunk {m.trunk_depth}×{m.trunk_width}, "
            f"heads {m.head_depth} layer(s) of width {m.head_width}",
            "heads": ", ".join(f"{h.name} ({h.apply})" for h in c.heads),
            "time range": f"{c.time_range[0]:.6g} s .. {c.time_range[1]:.6g} s → τ ∈ [−1, 1]; "
            f"default bake {c.frames} frames",
            "bounds": f"[{lo}] .. [{hi}] (outside: {g.out_of_bounds})",
        }

    def equals(self, other: MotionField) -> bool:
        """True when the configs are equal and every array is bit-identical."""
        return (
            self.config == other.config
            and self.arrays.keys() == other.arrays.keys()
            and all(np.array_equal(a.view(np.uint32), other.arrays[k].view(np.uint32)) for k, a in self.arrays.items())
        )

    def __repr__(self) -> str:
        return (
            f"MotionField(levels={self.config.grid.levels}, heads={list(self.config.head_names)}, "
            f"parameters={self.num_parameters}, time_range={self.config.time_range})"
        )

    def problems(self) -> list[Problem]:
        """Located problems of the field itself (the constructor already refuses bad arrays).

        Checks that the time planes of every level are not all zero, which would zero every
        feature (a warning: the field then outputs only its biases).
        """
        out = []
        for level in range(self.config.grid.levels):
            for plane, _, _ in PLANES:
                a = self.plane(level, plane)
                if not a.any():
                    out.append(
                        Problem(
                            f"motion.field.level{level}.plane_{plane}",
                            None,
                            None,
                            "plane is all zeros: every feature of this level is zero",
                            severity="warning",
                        )
                    )
        return out
