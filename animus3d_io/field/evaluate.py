"""Evaluating a motion field in numpy, in float32, in chunks of splats.

For a splat at ``p = (x, y, z)`` and a time ``t`` (seconds):

1. normalise: ``u = clamp(2 (p − bounds_min) / (bounds_max − bounds_min) − 1, −1, 1)`` and
   ``τ = clamp(2 (t − t0) / (t1 − t0) − 1, −1, 1)``;
2. per level l and plane ab (xy, xz, yz, xt, yt, zt), sample the ``[F, R_a, R_b]`` plane
   bilinearly at ``(u_a, u_b)`` with the *align_corners=True* convention: coordinate −1 is
   texel 0 and +1 texel R − 1, i.e. texel position ``(u + 1) / 2 · (R − 1)``;
3. ``f_l = ∏_planes sample`` (elementwise, F values) and ``f = concat_l f_l``;
4. ``h = relu(W h + b)`` through the trunk, then each head's MLP (ReLU between layers, linear last).

Because every splat shares the time, the three time planes are first reduced to ``[R_a, F]``
lines at τ, so a time plane costs two gathers per splat and the spatial planes can be reused
across the frames of a bake. The working set is bounded by ``chunk`` splats at a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..activations import logit, sigmoid
from ..splats import Splats
from .config import PLANES
from .model import MotionField

DEFAULT_CHUNK = 65536
"""Splats evaluated at once; at the default config the working set is about 80 MB (beyond the outputs)."""

QUAT_NORM_EPS = 1e-12
"""``normalize(q) = q / max(‖q‖, eps)``, as ``torch.nn.functional.normalize`` does."""


@dataclass(frozen=True, eq=False)
class FieldOffsets:
    """The raw head outputs of a field at one time (``[N, …]``) or several (``[T, N, …]``).

    Attributes:
        dmeans: ``[…, N, 3]`` position offsets (added).
        dquats: ``[…, N, 4]`` quaternion offsets (``q' = normalize(q + Δq)``), or None.
        dscales: ``[…, N, 3]`` log-scale offsets (``σ' = σ · exp(Δs)``), or None.
        dopacities: ``[…, N]`` logit offsets (``α' = sigmoid(logit α + Δo)``), or None.
    """

    dmeans: np.ndarray
    dquats: np.ndarray | None = None
    dscales: np.ndarray | None = None
    dopacities: np.ndarray | None = None


class _Tables:
    """Per-field arrays rearranged for fast gathers (built once, cached on the field)."""

    def __init__(self, field: MotionField):
        cfg = field.config
        self.lo = np.asarray(cfg.bounds_min, np.float32)
        self.scale = (2.0 / (np.asarray(cfg.bounds_max, np.float64) - np.asarray(cfg.bounds_min, np.float64))).astype(
            np.float32
        )
        self.levels = []
        for level in range(cfg.grid.levels):
            res = cfg.grid.level_resolution(level)
            space = {}
            time = {}
            for name, a, b in PLANES:
                plane = field.plane(level, name)
                if b == 3:
                    time[name] = (a, plane)
                else:
                    # [F, Ra, Rb] -> [Ra*Rb, F] so that one gather returns F contiguous values.
                    space[name] = (a, b, np.ascontiguousarray(plane.reshape(plane.shape[0], -1).T))
            self.levels.append((res, space, time))
        layer = lambda prefix: (
            np.ascontiguousarray(field.arrays[prefix + ".weight"].T),  # noqa: E731
            field.arrays[prefix + ".bias"],
        )
        self.trunk = [layer(f"mlp.trunk.{k}") for k in range(cfg.mlp.trunk_depth)]
        self.heads = {h.name: [layer(f"head.{h.name}.{k}") for k in range(cfg.mlp.head_depth)] for h in cfg.heads}


def _tables(field: MotionField) -> _Tables:
    tables = field._cache.get("numpy_tables")
    if tables is None:
        tables = _Tables(field)
        field._cache["numpy_tables"] = tables
    return tables


def _texel(u: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower texel index and weight of the upper texel for coordinates ``u`` in [−1, 1]."""
    p = (u + np.float32(1.0)) * np.float32(0.5) * np.float32(size - 1)
    i0 = np.minimum(p.astype(np.int64), size - 2)  # p ≥ 0, so truncation is floor
    return i0, (p - i0).astype(np.float32)


def _bilinear(
    table: np.ndarray, rb: int, ia: np.ndarray, wa: np.ndarray, ib: np.ndarray, wb: np.ndarray, out: np.ndarray
) -> None:
    """``out[n] = bilinear sample`` of a ``[Ra*Rb, F]`` table at texel ``(ia+wa, ib+wb)``."""
    idx = ia * rb + ib
    va, vb = np.float32(1) - wa, np.float32(1) - wb
    np.multiply(table[idx], (va * vb)[:, None], out=out)
    out += table[idx + 1] * (va * wb)[:, None]
    out += table[idx + rb] * (wa * vb)[:, None]
    out += table[idx + rb + 1] * (wa * wb)[:, None]


def _time_line(plane: np.ndarray, tau: float) -> np.ndarray:
    """A ``[F, R_a, R_t]`` time plane reduced at τ to a ``[R_a, F]`` line."""
    it, wt = _texel(np.asarray([tau], np.float32), plane.shape[2])
    it0, w = int(it[0]), np.float32(wt[0])
    line = plane[:, :, it0] * (np.float32(1) - w) + plane[:, :, it0 + 1] * w
    return np.ascontiguousarray(line.T)


def _mlp(h: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]], last_linear: bool) -> np.ndarray:
    for k, (wt, b) in enumerate(layers):
        h = h @ wt
        h += b
        if not (last_linear and k == len(layers) - 1):
            np.maximum(h, 0, out=h)
    return h


def _normalise_points(tables: _Tables, means: np.ndarray) -> np.ndarray:
    u = (means.astype(np.float32) - tables.lo) * tables.scale - np.float32(1.0)
    return np.clip(u, -1.0, 1.0, out=u)


def _check_means(means: np.ndarray) -> np.ndarray:
    m = np.asarray(means)
    if m.ndim != 2 or m.shape[1] != 3:
        raise ValueError(f"means: shape {list(m.shape)}: must be [N, 3]")
    finite = np.isfinite(m).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise ValueError(
            f"means: row {i}: value {m[i].tolist()}: not finite; a motion field needs finite positions "
            f"({int((~finite).sum())} rows in all)"
        )
    return m


def _check_times(times: np.ndarray) -> np.ndarray:
    t = np.atleast_1d(np.asarray(times, dtype=np.float64))
    if t.ndim != 1 or not np.isfinite(t).all():
        raise ValueError(f"times: {t.tolist()[:8]}: must be a [T] array of finite seconds")
    return t


def evaluate_many(
    field: MotionField, means: np.ndarray, times: np.ndarray, chunk: int = DEFAULT_CHUNK, progress=None
) -> FieldOffsets:
    """The field's offsets for ``N`` splats at ``T`` times.

    Args:
        field: the motion field.
        means: ``[N, 3]`` canonical positions (finite; outside the bounds they are clamped).
        times: ``[T]`` seconds (outside the field's time range they are clamped).
        chunk: splats evaluated at once (bounds the working set).
        progress: optional callable ``progress(done_splats)`` called after each chunk.

    Returns:
        :class:`FieldOffsets` with ``[T, N, …]`` float32 arrays.
    """
    means = _check_means(means)
    times = _check_times(times)
    if int(chunk) < 1:
        raise ValueError(f"chunk {chunk!r}: must be ≥ 1")
    cfg = field.config
    tables = _tables(field)
    n, t_count, width_f = means.shape[0], times.shape[0], cfg.grid.features
    taus = np.clip(cfg.tau(times), -1.0, 1.0)
    # Time lines per (time, level): tiny, computed once for all chunks.
    lines = [
        [
            {name: (a, _time_line(plane, float(tau))) for name, (a, plane) in time.items()}
            for (_, _, time) in tables.levels
        ]
        for tau in taus
    ]
    outs = {h.name: np.empty((t_count, n, h.size), np.float32) for h in cfg.heads}
    for start in range(0, n, int(chunk)):
        stop = min(n, start + int(chunk))
        u = _normalise_points(tables, means[start:stop])
        m = stop - start
        space = np.empty((m, width_f * len(tables.levels)), np.float32)
        tmp = np.empty((m, width_f), np.float32)
        texels = []
        for lv, (res, planes, _) in enumerate(tables.levels):
            per_axis = [_texel(u[:, ax], res[ax]) for ax in range(3)]
            texels.append(per_axis)
            block = space[:, lv * width_f : (lv + 1) * width_f]
            first = True
            for _, (a, b, table) in planes.items():
                (ia, wa), (ib, wb) = per_axis[a], per_axis[b]
                _bilinear(table, res[b], ia, wa, ib, wb, block if first else tmp)
                if not first:
                    block *= tmp
                first = False
        feats = np.empty_like(space)
        for k in range(t_count):
            feats[...] = space
            for lv in range(len(tables.levels)):
                block = feats[:, lv * width_f : (lv + 1) * width_f]
                for _, (a, line) in lines[k][lv].items():
                    ia, wa = texels[lv][a]
                    np.multiply(line[ia], (np.float32(1) - wa)[:, None], out=tmp)
                    tmp += line[ia + 1] * wa[:, None]
                    block *= tmp
            trunk = _mlp(feats, tables.trunk, last_linear=False)
            for name, layers in tables.heads.items():
                outs[name][k, start:stop] = _mlp(trunk, layers, last_linear=True)  # _mlp never writes its input
        if progress is not None:
            progress(stop)
    return FieldOffsets(
        dmeans=outs["dpos"],
        dquats=outs.get("drot"),
        dscales=outs.get("dscale"),
        dopacities=None if "dopacity" not in outs else outs["dopacity"][..., 0],
    )


def evaluate(field: MotionField, means: np.ndarray, t: float, chunk: int = DEFAULT_CHUNK) -> FieldOffsets:
    """The field's offsets for ``N`` splats at one time ``t`` seconds.

    Args:
        field: the motion field.
        means: ``[N, 3]`` canonical positions; positions outside the field's bounds are
            clamped to them (never NaN); non-finite positions raise ValueError.
        t: seconds; clamped to the field's time range.
        chunk: splats evaluated at once; the working set stays bounded for any N.

    Returns:
        :class:`FieldOffsets` with ``[N, …]`` float32 arrays.
    """
    many = evaluate_many(field, means, np.asarray([float(t)]), chunk=chunk)
    first = lambda a: None if a is None else a[0]  # noqa: E731
    return FieldOffsets(many.dmeans[0], first(many.dquats), first(many.dscales), first(many.dopacities))


def normalize_quats_eps(q: np.ndarray) -> np.ndarray:
    """``q / max(‖q‖, 1e-12)`` along the last axis in float64, returned float32 (never NaN)."""
    q64 = np.asarray(q, dtype=np.float64)
    norm = np.maximum(np.linalg.norm(q64, axis=-1, keepdims=True), QUAT_NORM_EPS)
    return (q64 / norm).astype(np.float32)


def apply_offsets(canonical: Splats, offsets: FieldOffsets) -> Splats:
    """The canonical splats moved by one time's offsets (``[N, …]``).

    ``x' = x + Δx``; ``q' = normalize(q + Δq)``; ``σ' = σ · exp(Δs)``;
    ``α' = sigmoid(logit α + Δo)`` (α = 0 and 1 use the finite logits of
    :func:`animus3d_io.activations.logit`).
    """
    means = canonical.means.astype(np.float64) + offsets.dmeans
    quats = canonical.quats if offsets.dquats is None else normalize_quats_eps(canonical.quats + offsets.dquats)
    scales = canonical.scales
    if offsets.dscales is not None:
        scales = (canonical.scales.astype(np.float64) * np.exp(offsets.dscales.astype(np.float64))).astype(np.float32)
    opacities = canonical.opacities
    if offsets.dopacities is not None:
        opacities = sigmoid(logit(canonical.opacities).astype(np.float64) + offsets.dopacities)
    return canonical.replace(means=means, quats=quats, scales=scales, opacities=opacities)
