"""Reading motion back from glTF: morph-weight animations and STEP-scale flipbooks.

Morph mode: at keyframe k the weights are ``w_k`` and each attribute is
``base + Σ_j w_kj Δ_j``. Between keyframes glTF blends weights linearly; a blended quaternion is
no longer unit length and must be renormalised by the client (our reader renormalises every
frame). Our writer's weights are one-hot, so frame k is recovered as ``base + Δ_k`` exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...errors import FormatError
from ...motion import BakedMotion
from .accessors import AccessorReader
from .names import OPACITY, ROTATION, SCALE
from .primitive import PrimitiveData


def weights_keyframes(reader: AccessorReader, node: int, n_targets: int) -> tuple[np.ndarray, np.ndarray] | None:
    """``(times [T], weights [T, n_targets])`` of the first animation channel driving ``node``'s weights."""
    for a, anim in enumerate(reader.doc.get("animations", [])):
        if not isinstance(anim, dict):
            continue
        for c, ch in enumerate(anim.get("channels", [])):
            target = ch.get("target", {}) if isinstance(ch, dict) else {}
            if target.get("node") != node or target.get("path") != "weights":
                continue
            where = f"animations[{a}].channels[{c}]"
            samplers = anim.get("samplers", [])
            s = ch.get("sampler")
            if not isinstance(s, int) or not 0 <= s < len(samplers):
                raise FormatError(
                    "sampler index out of range", path=reader.path, element=where, attribute="sampler", value=s
                )
            sampler = samplers[s]
            times = reader.read(sampler.get("input"))[:, 0].astype(np.float64)
            values = reader.read(sampler.get("output"))[:, 0]
            interp = sampler.get("interpolation", "LINEAR")
            per_key = n_targets * (3 if interp == "CUBICSPLINE" else 1)
            if values.shape[0] != times.shape[0] * per_key:
                raise FormatError(
                    f"a weights sampler needs {per_key} outputs per keyframe ({times.shape[0]} keys)",
                    path=reader.path,
                    element=f"animations[{a}].samplers[{s}]",
                    attribute="output",
                    value=values.shape[0],
                )
            w = values.reshape(times.shape[0], -1)
            if interp == "CUBICSPLINE":
                w = w[:, n_targets : 2 * n_targets]
            return times, w
    return None


def _blend(base: np.ndarray, deltas: list[np.ndarray], w: np.ndarray) -> np.ndarray:
    """``base + Σ w_j Δ_j`` in float64 (exact ``base + Δ_k`` for a one-hot row)."""
    hot = np.flatnonzero(w)
    if hot.size == 1 and w[hot[0]] == 1.0:
        return base.astype(np.float64) + deltas[hot[0]]
    out = base.astype(np.float64).copy()
    for j in hot:
        out += float(w[j]) * deltas[j].astype(np.float64)
    return out


def _offsets(deltas: list[np.ndarray], w: np.ndarray) -> np.ndarray:
    hot = np.flatnonzero(w)
    if hot.size == 1 and w[hot[0]] == 1.0:
        return deltas[hot[0]]
    out = np.zeros_like(deltas[0], dtype=np.float64)
    for j in hot:
        out += float(w[j]) * deltas[j].astype(np.float64)
    return out.astype(np.float32)


def morph_motion(
    base: PrimitiveData, targets: list[dict[str, np.ndarray]], times: np.ndarray, weights: np.ndarray
) -> tuple[BakedMotion, np.ndarray | None]:
    """Baked frames at each keyframe, and the frames' raw xyzw quaternions (None if not animated)."""
    n = base.count
    get = lambda name: [t.get(name) for t in targets]  # noqa: E731
    pos = [d if d is not None else np.zeros((n, 3), np.float32) for d in get("POSITION")]
    offsets = np.stack([_offsets(pos, weights[k]) for k in range(times.shape[0])])

    def frames(name: str, value: np.ndarray) -> np.ndarray | None:
        ds = get(name)
        if all(d is None for d in ds):
            return None
        zero = np.zeros_like(value)
        filled = [zero if d is None else d for d in ds]
        return np.stack([_blend(value, filled, weights[k]) for k in range(times.shape[0])]).astype(np.float32)

    quats = frames(ROTATION, base.quats_xyzw)
    scales = frames(SCALE, base.scales)
    opac = frames(OPACITY, base.opacities)
    return BakedMotion(times=times, offsets=offsets, quats=None, scales=scales, opacities=opac), quats


def flipbook_keyframes(reader: AccessorReader, anim_index: Any, node: int) -> np.ndarray | None:
    """Times at which a STEP scale channel of ``node`` turns it on (scale ≠ 0)."""
    anims = reader.doc.get("animations", [])
    if not isinstance(anim_index, int) or not 0 <= anim_index < len(anims):
        return None
    anim = anims[anim_index]
    for ch in anim.get("channels", []):
        target = ch.get("target", {})
        if target.get("node") == node and target.get("path") == "scale":
            sampler = anim["samplers"][ch["sampler"]]
            times = reader.read(sampler["input"])[:, 0].astype(np.float64)
            values = reader.read(sampler["output"])
            if values.shape[0] != times.shape[0]:
                raise FormatError(
                    "a scale sampler needs one output per keyframe",
                    path=reader.path,
                    element=f"animations[{anim_index}]",
                    attribute="output",
                    value=values.shape[0],
                )
            return times[np.any(values != 0, axis=1)]
    return None
