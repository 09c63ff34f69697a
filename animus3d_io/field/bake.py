"""Baking a motion field into frames: a pure function from (field, canonical splats, times) to
:class:`~animus3d_io.motion.BakedMotion`. Baking an asset's motion lives in :mod:`.motion`."""

from __future__ import annotations

import numpy as np

from ..activations import logit, sigmoid
from ..errors import FormatError
from ..motion import BakedMotion
from ..progress import progress
from ..splats import Splats
from .evaluate import DEFAULT_CHUNK, evaluate_many, normalize_quats_eps
from .model import MotionField


def bake_field(field: MotionField, canonical: Splats, times: np.ndarray, chunk: int = DEFAULT_CHUNK) -> BakedMotion:
    """Frames of ``canonical`` moved by ``field`` at ``times``.

    Args:
        field: the motion field.
        canonical: the N canonical splats.
        times: ``[T]`` strictly increasing seconds.
        chunk: splats evaluated at once.

    Returns:
        A :class:`BakedMotion` with ``offsets = Δx``, and absolute per-frame
        ``quats = normalize(q + Δq)``, ``scales = σ·exp(Δs)``, ``opacities = sigmoid(logit α + Δo)``
        for the heads the field has (None for the others).
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    if times.size == 0:
        raise ValueError("bake: times is empty; a motion needs at least one frame")
    if times.size > 1 and not (np.diff(times) > 0).all():
        raise ValueError(f"bake: times {times.tolist()[:8]}: must be strictly increasing")
    cfg = field.config
    n, t_count = canonical.count, times.size
    offsets = np.empty((t_count, n, 3), np.float32)
    quats = np.empty((t_count, n, 4), np.float32) if cfg.has_head("drot") else None
    scales = np.empty((t_count, n, 3), np.float32) if cfg.has_head("dscale") else None
    opacities = np.empty((t_count, n), np.float32) if cfg.has_head("dopacity") else None
    logit_alpha = logit(canonical.opacities) if opacities is not None else None
    block = int(chunk)
    for start in progress(range(0, n, block), desc="baking motion field", total=-(-n // block)):
        stop = min(n, start + block)
        off = evaluate_many(field, canonical.means[start:stop], times, chunk=chunk)
        offsets[:, start:stop] = off.dmeans
        for k in range(t_count):
            if quats is not None:
                dquats = _head(off.dquats, "drot", field)
                quats[k, start:stop] = normalize_quats_eps(canonical.quats[start:stop] + dquats[k])
            if scales is not None:
                dscales = _head(off.dscales, "dscale", field)
                scales[k, start:stop] = canonical.scales[start:stop] * np.exp(dscales[k].astype(np.float64))
            if opacities is not None and logit_alpha is not None:  # both set when the field has dopacity
                dopacities = _head(off.dopacities, "dopacity", field)
                opacities[k, start:stop] = sigmoid(logit_alpha[start:stop].astype(np.float64) + dopacities[k])
    return BakedMotion(times=times, offsets=offsets, quats=quats, scales=scales, opacities=opacities)


def _head(values: np.ndarray | None, name: str, field: MotionField) -> np.ndarray:
    """The output of head ``name``, which the field's config declares (so evaluation produced it)."""
    if values is None:
        raise FormatError(
            f"motion field head {name!r} is declared but gave no output", path=field.source, attribute=name
        )
    return values
