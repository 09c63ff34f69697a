"""The configuration of a neural motion field: a multi-resolution HexPlane with MLP decoders.

Everything needed to evaluate the field from its arrays is here; nothing depends on torch.
The defaults follow 4D-GS (Wu et al., CVPR 2024) where the Animus3D paper names it as its
motion field, scaled where noted; see ``docs/motion_field.md`` for where each default comes from.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

CONFIG_FORMAT = "animus3d.motion_field"
CONFIG_VERSION = 1

PLANES: tuple[tuple[str, int, int], ...] = (
    ("xy", 0, 1),
    ("xz", 0, 2),
    ("yz", 1, 2),
    ("xt", 0, 3),
    ("yt", 1, 3),
    ("zt", 2, 3),
)
"""The six planes of one level: (suffix, axis a, axis b), axes 0,1,2,3 = x,y,z,t.

A plane ``level{l}.plane_{ab}`` has shape ``[F, R_a, R_b]``: its second axis runs along
coordinate a, its third along coordinate b.
"""

HEAD_KINDS: dict[str, tuple[int, str]] = {
    "dpos": (3, "add"),
    "drot": (4, "add_normalize"),
    "dscale": (3, "log_add"),
    "dopacity": (1, "logit_add"),
}
"""Every head the field may have: name -> (output size, how the output applies).

- ``add``: ``x' = x + Δx`` (positions).
- ``add_normalize``: ``q' = normalize(q + Δq)`` (w, x, y, z quaternions, as 4D-GS does).
- ``log_add``: ``log σ' = log σ + Δs``, i.e. ``σ' = σ · exp(Δs)`` (linear σ).
- ``logit_add``: ``logit α' = logit α + Δo``, i.e. ``α' = sigmoid(logit α + Δo)``.
"""

COMBINE_PLANES = ("product",)
COMBINE_LEVELS = ("concat",)
ACTIVATIONS = ("relu",)

MAX_RESOLUTION = 2048
"""Largest level-0 grid resolution per axis (R_x, R_y, R_z and R_t); 4D-GS uses 64 and 25."""
MAX_MULTIRES = 16
"""Largest per-level factor on the spatial resolutions."""
MAX_LEVELS = 8
"""Most grid levels (``len(multires)``)."""
MAX_FEATURES = 512
"""Largest plane feature width F."""
MAX_WIDTH = 4096
"""Largest MLP layer width (trunk and heads)."""
MAX_DEPTH = 64
"""Most layers in the trunk, and in each head."""
MAX_FRAMES = 10_000
"""Most default baked frames (the paper bakes 16)."""
LIMITS: dict[str, tuple[int, int]] = {
    "grid.resolution": (2, MAX_RESOLUTION),
    "grid.multires": (1, MAX_MULTIRES),
    "grid.features": (1, MAX_FEATURES),
    "mlp.trunk_width": (1, MAX_WIDTH),
    "mlp.trunk_depth": (1, MAX_DEPTH),
    "mlp.head_width": (1, MAX_WIDTH),
    "mlp.head_depth": (1, MAX_DEPTH),
    "time.frames": (2, MAX_FRAMES),
}
"""``(minimum, maximum)`` of every integer of the config; ``schemas/motion_field_config.schema.json``
states the same bounds, so that a file can never ask for 2³¹ layers or a 10⁶-texel grid."""


def _int(value: Any, name: str) -> int:
    """``value`` as an int within :data:`LIMITS` ``[name]``, or a ValueError that quotes it."""
    lo, hi = LIMITS[name]
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    if not ok or not np.isfinite(value) or int(value) != value or not lo <= int(value) <= hi:
        raise ValueError(f"motion field config: {name} {value!r}: must be an integer in {lo}..{hi}")
    return int(value)


def _ints(values: Any, name: str) -> tuple[int, ...]:
    try:
        items = tuple(values)
    except TypeError:
        raise ValueError(f"motion field config: {name} {values!r}: must be a list of integers") from None
    return tuple(_int(v, name) for v in items)


@dataclass(frozen=True)
class GridConfig:
    """The HexPlane grid.

    Attributes:
        resolution: ``(R_x, R_y, R_z, R_t)`` of level 0; each at least 2.
        multires: per level, the factor applied to the *spatial* resolutions (time keeps
            ``R_t`` at every level, as in 4D-GS and K-Planes). ``(1, 2)`` gives two levels.
        features: F, the feature width of every plane.
        combine_planes: how the six samples of one level combine: ``"product"`` (elementwise).
        combine_levels: how levels combine: ``"concat"`` (giving ``F · levels`` features).
        align_corners: True: coordinate −1 is the centre of the first texel and +1 the centre of
            the last (``grid_sample(..., align_corners=True)``); the only supported value.
        out_of_bounds: ``"clamp"``: normalised coordinates are clamped to [−1, 1] before sampling,
            so points outside the bounds take the value at the nearest face; the only value.
    """

    resolution: tuple[int, int, int, int] = (64, 64, 64, 25)
    multires: tuple[int, ...] = (1, 2)
    features: int = 32
    combine_planes: str = "product"
    combine_levels: str = "concat"
    align_corners: bool = True
    out_of_bounds: str = "clamp"

    def __post_init__(self) -> None:
        object.__setattr__(self, "resolution", _ints(self.resolution, "grid.resolution"))
        object.__setattr__(self, "multires", _ints(self.multires, "grid.multires"))
        if len(self.resolution) != 4:
            raise ValueError(
                f"motion field config: grid.resolution {list(self.resolution)}: need 4 values in 2..{MAX_RESOLUTION}"
            )
        if not 1 <= len(self.multires) <= MAX_LEVELS:
            raise ValueError(
                f"motion field config: grid.multires {list(self.multires)}: need 1..{MAX_LEVELS} "
                f"values in 1..{MAX_MULTIRES}"
            )
        object.__setattr__(self, "features", _int(self.features, "grid.features"))
        for name, allowed in (
            ("combine_planes", COMBINE_PLANES),
            ("combine_levels", COMBINE_LEVELS),
            ("out_of_bounds", ("clamp",)),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"motion field config: grid.{name} {getattr(self, name)!r}: must be one of {allowed}")
        if self.align_corners is not True:
            raise ValueError(f"motion field config: grid.align_corners {self.align_corners!r}: only true is supported")

    @property
    def levels(self) -> int:
        """The number of levels."""
        return len(self.multires)

    def level_resolution(self, level: int) -> tuple[int, int, int, int]:
        """``(R_x, R_y, R_z, R_t)`` of ``level``."""
        m = self.multires[level]
        rx, ry, rz, rt = self.resolution
        return (rx * m, ry * m, rz * m, rt)

    def plane_shape(self, level: int, plane: str) -> tuple[int, int, int]:
        """``[F, R_a, R_b]`` of plane ``plane`` (e.g. ``"xt"``) at ``level``."""
        res = self.level_resolution(level)
        for name, a, b in PLANES:
            if name == plane:
                return (self.features, res[a], res[b])
        raise KeyError(f"no plane {plane!r}; planes are {[p[0] for p in PLANES]}")

    @property
    def output_features(self) -> int:
        """Width of the combined feature fed to the MLP."""
        return self.features * self.levels


@dataclass(frozen=True)
class MLPConfig:
    """The decoder: a shared ReLU trunk, then one small ReLU MLP per head.

    ``h = relu(W_k h + b_k)`` for each of the ``trunk_depth`` trunk layers (width ``trunk_width``),
    then per head ``head_depth − 1`` layers ``h = relu(W h + b)`` of width ``head_width`` and a
    final linear layer to the head's size. This is 4D-GS's ``feature_out`` + ``*_deform`` layout.

    Attributes:
        trunk_width: width of the trunk layers.
        trunk_depth: number of trunk layers (≥ 1).
        head_width: width of the hidden head layers.
        head_depth: number of linear layers per head (≥ 1; the last one outputs the offset).
        activation: ``"relu"``, the only one.
    """

    trunk_width: int = 64
    trunk_depth: int = 1
    head_width: int = 64
    head_depth: int = 2
    activation: str = "relu"

    def __post_init__(self) -> None:
        for name in ("trunk_width", "trunk_depth", "head_width", "head_depth"):
            object.__setattr__(self, name, _int(getattr(self, name), f"mlp.{name}"))
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"motion field config: mlp.activation {self.activation!r}: must be one of {ACTIVATIONS}")


@dataclass(frozen=True)
class HeadConfig:
    """One output head.

    Attributes:
        name: ``dpos``, ``drot``, ``dscale`` or ``dopacity``.
        size: its output width (3, 4, 3, 1), fixed by the name.
        apply: how its output applies (``add``, ``add_normalize``, ``log_add``, ``logit_add``),
            fixed by the name; recorded so that a file says how to use it.
    """

    name: str
    size: int = 0
    apply: str = ""

    def __post_init__(self) -> None:
        if self.name not in HEAD_KINDS:
            raise ValueError(f"motion field config: head {self.name!r}: must be one of {list(HEAD_KINDS)}")
        size, apply = HEAD_KINDS[self.name]
        if self.size in (0, None):
            object.__setattr__(self, "size", size)
        if self.apply in ("", None):
            object.__setattr__(self, "apply", apply)
        if self.size != size:
            raise ValueError(f"motion field config: head {self.name!r}: size {self.size!r}: must be {size}")
        if self.apply != apply:
            raise ValueError(f"motion field config: head {self.name!r}: apply {self.apply!r}: must be {apply!r}")


def _default_heads() -> tuple[HeadConfig, ...]:
    return (HeadConfig("dpos"), HeadConfig("drot"))


@dataclass(frozen=True)
class MotionFieldConfig:
    """A motion field's frozen configuration (see ``docs/motion_field.md``).

    Attributes:
        bounds_min: ``(x, y, z)`` lower corner of the box mapped to [−1, 1]³.
        bounds_max: ``(x, y, z)`` upper corner; each coordinate strictly above ``bounds_min``.
        time_range: ``(t0, t1)`` seconds, t1 > t0, mapped to τ ∈ [−1, 1] by
            ``τ = 2 (t − t0) / (t1 − t0) − 1`` (not [0, 1]: 4D-GS's [0, 1] leaves half the
            time planes unused). Times outside are clamped, like positions.
        frames: T, the number of evenly spaced frames (ends included) the field is baked at when
            no frame rate is given (16 in the paper).
        grid: the HexPlane, see :class:`GridConfig`.
        mlp: the decoder, see :class:`MLPConfig`.
        heads: the output heads; ``dpos`` is required and comes first.
    """

    bounds_min: tuple[float, float, float] = (-1.0, -1.0, -1.0)
    bounds_max: tuple[float, float, float] = (1.0, 1.0, 1.0)
    time_range: tuple[float, float] = (0.0, 1.0)
    frames: int = 16
    grid: GridConfig = field(default_factory=GridConfig)
    mlp: MLPConfig = field(default_factory=MLPConfig)
    heads: tuple[HeadConfig, ...] = field(default_factory=_default_heads)

    def __post_init__(self) -> None:
        lo = tuple(float(v) for v in self.bounds_min)
        hi = tuple(float(v) for v in self.bounds_max)
        if len(lo) != 3 or len(hi) != 3:
            raise ValueError(f"motion field config: bounds {list(lo)}, {list(hi)}: need 3 values each")
        if not all(np.isfinite(lo + hi)) or not all(h > lo_ for lo_, h in zip(lo, hi)):
            raise ValueError(
                f"motion field config: bounds min {list(lo)} max {list(hi)}: "
                "must be finite with max > min on every axis"
            )
        object.__setattr__(self, "bounds_min", lo)
        object.__setattr__(self, "bounds_max", hi)
        t0, t1 = (float(v) for v in self.time_range)
        if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
            raise ValueError(f"motion field config: time_range {[t0, t1]}: must be finite with t1 > t0")
        object.__setattr__(self, "time_range", (t0, t1))
        object.__setattr__(self, "frames", _int(self.frames, "time.frames"))
        heads = tuple(h if isinstance(h, HeadConfig) else HeadConfig(str(h)) for h in self.heads)
        names = [h.name for h in heads]
        if not names or names[0] != "dpos" or len(set(names)) != len(names):
            raise ValueError(f"motion field config: heads {names}: need 'dpos' first and no repeats")
        object.__setattr__(self, "heads", heads)

    # ------------------------------------------------------------------ helpers
    @property
    def head_names(self) -> tuple[str, ...]:
        """Names of the heads, in order."""
        return tuple(h.name for h in self.heads)

    def has_head(self, name: str) -> bool:
        """True when the field has head ``name``."""
        return name in self.head_names

    def replace(self, **changes: Any) -> MotionFieldConfig:
        """A copy with some fields replaced."""
        return replace(self, **changes)

    def tau(self, t: float | np.ndarray) -> np.ndarray:
        """Normalised time ``τ = 2 (t − t0)/(t1 − t0) − 1`` in float64 (not clamped)."""
        t0, t1 = self.time_range
        return 2.0 * (np.asarray(t, dtype=np.float64) - t0) / (t1 - t0) - 1.0

    def frame_times(self, frames: int | None = None) -> np.ndarray:
        """``[frames]`` evenly spaced seconds over ``time_range``, both ends included."""
        n = self.frames if frames is None else int(frames)
        if n < 1:
            raise ValueError(f"frames {frames!r}: must be ≥ 1")
        return np.linspace(self.time_range[0], self.time_range[1], n, dtype=np.float64)

    def array_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every array the field holds: name -> shape, in storage order.

        Names: ``level{l}.plane_{xy,xz,yz,xt,yt,zt}`` ``[F, R_a, R_b]``;
        ``mlp.trunk.{k}.weight`` ``[out, in]`` and ``.bias`` ``[out]``;
        ``head.{name}.{k}.weight`` / ``.bias`` likewise (k = 0 … head_depth − 1).
        """
        shapes: dict[str, tuple[int, ...]] = {}
        for level in range(self.grid.levels):
            for plane, _, _ in PLANES:
                shapes[f"level{level}.plane_{plane}"] = self.grid.plane_shape(level, plane)
        width_in = self.grid.output_features
        for k in range(self.mlp.trunk_depth):
            shapes[f"mlp.trunk.{k}.weight"] = (self.mlp.trunk_width, width_in)
            shapes[f"mlp.trunk.{k}.bias"] = (self.mlp.trunk_width,)
            width_in = self.mlp.trunk_width
        for head in self.heads:
            w_in = width_in
            for k in range(self.mlp.head_depth):
                w_out = head.size if k == self.mlp.head_depth - 1 else self.mlp.head_width
                shapes[f"head.{head.name}.{k}.weight"] = (w_out, w_in)
                shapes[f"head.{head.name}.{k}.bias"] = (w_out,)
                w_in = w_out
        return shapes

    @property
    def num_arrays(self) -> int:
        """How many arrays :meth:`array_shapes` lists (without listing them)."""
        return 6 * self.grid.levels + 2 * self.mlp.trunk_depth + 2 * self.mlp.head_depth * len(self.heads)

    @property
    def num_parameters(self) -> int:
        """Total number of float32 values, in closed form (equal to the sum over :meth:`array_shapes`)."""
        g, m = self.grid, self.mlp
        f = g.features
        planes = 0
        for level in range(g.levels):
            res = g.level_resolution(level)
            planes += f * sum(res[a] * res[b] for _, a, b in PLANES)
        trunk = m.trunk_width * (g.output_features + 1) + (m.trunk_depth - 1) * m.trunk_width * (m.trunk_width + 1)
        heads = 0
        for head in self.heads:
            if m.head_depth == 1:
                heads += head.size * (m.trunk_width + 1)
            else:
                heads += (
                    m.head_width * (m.trunk_width + 1)
                    + (m.head_depth - 2) * m.head_width * (m.head_width + 1)
                    + head.size * (m.head_width + 1)
                )
        return planes + trunk + heads

    # ------------------------------------------------------------------ JSON
    def to_json(self) -> dict[str, Any]:
        """A JSON-serialisable dict, valid against ``schemas/motion_field_config.schema.json``."""
        g, m = self.grid, self.mlp
        return {
            "format": CONFIG_FORMAT,
            "version": CONFIG_VERSION,
            "bounds": {"min": list(self.bounds_min), "max": list(self.bounds_max)},
            "time": {"range": list(self.time_range), "normalized": [-1.0, 1.0], "frames": self.frames},
            "grid": {
                "resolution": list(g.resolution),
                "multires": list(g.multires),
                "features": g.features,
                "combine_planes": g.combine_planes,
                "combine_levels": g.combine_levels,
                "align_corners": g.align_corners,
                "out_of_bounds": g.out_of_bounds,
            },
            "mlp": {
                "trunk_width": m.trunk_width,
                "trunk_depth": m.trunk_depth,
                "head_width": m.head_width,
                "head_depth": m.head_depth,
                "activation": m.activation,
            },
            "heads": [{"name": h.name, "size": h.size, "apply": h.apply} for h in self.heads],
        }

    @staticmethod
    def from_json(data: dict[str, Any]) -> MotionFieldConfig:
        """Inverse of :meth:`to_json`, after checking ``data`` against the JSON Schema.

        Raises:
            ValueError: the dict does not match the schema or the values are inconsistent;
                the message names the offending key and value.
        """
        from .schema import check_config_json

        check_config_json(data)
        g, m, t = data["grid"], data["mlp"], data["time"]
        return MotionFieldConfig(
            bounds_min=tuple(data["bounds"]["min"]),
            bounds_max=tuple(data["bounds"]["max"]),
            time_range=tuple(t["range"]),
            frames=int(t.get("frames", 16)),
            grid=GridConfig(
                resolution=tuple(g["resolution"]),
                multires=tuple(g["multires"]),
                features=int(g["features"]),
                combine_planes=g.get("combine_planes", "product"),
                combine_levels=g.get("combine_levels", "concat"),
                align_corners=bool(g.get("align_corners", True)),
                out_of_bounds=g.get("out_of_bounds", "clamp"),
            ),
            mlp=MLPConfig(
                trunk_width=int(m["trunk_width"]),
                trunk_depth=int(m["trunk_depth"]),
                head_width=int(m["head_width"]),
                head_depth=int(m["head_depth"]),
                activation=m.get("activation", "relu"),
            ),
            heads=tuple(HeadConfig(h["name"], int(h.get("size", 0)), h.get("apply", "")) for h in data["heads"]),
        )


def bounds_for(means: np.ndarray, margin: float = 0.1) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """An axis-aligned box around ``means`` ``[N, 3]``, grown by ``margin`` × its extent per side.

    Degenerate axes (all points level) get a half-width of ``margin`` × the largest extent (or
    ``margin`` when every extent is zero), so the box always has positive size.
    """
    pts = np.asarray(means, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] == 0 or not np.isfinite(pts).all():
        raise ValueError("bounds_for: means must be a non-empty [N, 3] array of finite values")
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    extent = hi - lo
    big = float(extent.max())
    pad = np.where(extent > 0, extent * margin, (big if big > 0 else 1.0) * margin)
    return tuple((lo - pad).tolist()), tuple((hi + pad).tolist())
