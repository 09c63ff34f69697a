"""Decoding one KHR_gaussian_splatting primitive (and its morph targets) into float arrays."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import FormatError
from .accessors import AccessorReader
from .names import KHR, OPACITY, ROTATION, SCALE, sh_name

_SH_RE = re.compile(rf"^{re.escape(KHR)}:SH_DEGREE_(\d+)_COEF_(\d+)$")


@dataclass
class PrimitiveData:
    """Float32 arrays of one splat primitive, in glTF order and frame.

    Attributes:
        means: ``[N, 3]``.
        quats_xyzw: ``[N, 4]`` as stored (dequantized, not renormalised), x, y, z, w.
        scales: ``[N, 3]`` linear σ.
        opacities: ``[N]`` linear α.
        sh: ``[N, K, 3]``.
        accessors: attribute name → accessor index (to tell shared from per-frame data).
    """

    means: np.ndarray
    quats_xyzw: np.ndarray
    scales: np.ndarray
    opacities: np.ndarray
    sh: np.ndarray
    accessors: dict[str, int]

    @property
    def count(self) -> int:
        """N."""
        return int(self.means.shape[0])


def sh_degree_of(attributes: dict[str, Any], where: str, path: Any) -> int:
    """The SH degree named by the attributes; FormatError if degree 0 is missing or bands are incomplete."""
    present: dict[int, set[int]] = {}
    for name in attributes:
        m = _SH_RE.match(name)
        if m:
            present.setdefault(int(m.group(1)), set()).add(int(m.group(2)))
    if 0 not in present:
        raise FormatError("the required attribute is missing", path=path, element=where, attribute=sh_name(0, 0))
    degree = max(present)
    if degree > 3:
        raise FormatError(
            "SH degree above 3 is not supported", path=path, element=where, attribute=sh_name(degree, 0), value=degree
        )
    for lvl in range(degree + 1):
        missing = sorted(set(range(2 * lvl + 1)) - present.get(lvl, set()))
        if missing:
            raise FormatError(
                f"SH degree {degree} needs every coefficient of degree {lvl} (degrees must be complete)",
                path=path,
                element=where,
                attribute=sh_name(lvl, missing[0]),
            )
        extra = sorted(present.get(lvl, set()) - set(range(2 * lvl + 1)))
        if extra:
            raise FormatError(
                f"degree {lvl} has coefficients 0..{2 * lvl} only",
                path=path,
                element=where,
                attribute=sh_name(lvl, extra[0]),
            )
    return degree


def _check_shape(arr: np.ndarray, comps: int, count: int, name: str, where: str, path: Any) -> np.ndarray:
    if arr.shape[1] != comps:
        want = "SCALAR" if comps == 1 else f"VEC{comps}"
        raise FormatError(
            f"accessor type must be {want}",
            path=path,
            element=where,
            attribute=name,
            value=f"{arr.shape[1]} components",
        )
    if arr.shape[0] != count:
        raise FormatError(
            f"count differs from POSITION's {count} (every attribute needs one value per splat)",
            path=path,
            element=where,
            attribute=name,
            value=arr.shape[0],
        )
    return arr


def read_attribute(
    reader: AccessorReader, attributes: dict[str, Any], name: str, comps: int, count: int | None, where: str
) -> np.ndarray:
    """Attribute ``name`` as float32 ``[count, comps]`` with its type and count checked."""
    if name not in attributes:
        raise FormatError("the required attribute is missing", path=reader.path, element=where, attribute=name)
    arr = reader.read(attributes[name])
    return _check_shape(arr, comps, arr.shape[0] if count is None else count, name, where, reader.path)


def decode_primitive(reader: AccessorReader, prim: dict[str, Any], where: str) -> PrimitiveData:
    """The splats of one primitive (structure checked; value ranges are the caller's business)."""
    attributes = prim.get("attributes")
    if not isinstance(attributes, dict):
        raise FormatError("a primitive needs an 'attributes' object", path=reader.path, element=where)
    means = read_attribute(reader, attributes, "POSITION", 3, None, where)
    n = means.shape[0]
    quats = read_attribute(reader, attributes, ROTATION, 4, n, where)
    scales = read_attribute(reader, attributes, SCALE, 3, n, where)
    opac = read_attribute(reader, attributes, OPACITY, 1, n, where)[:, 0]
    degree = sh_degree_of(attributes, where, reader.path)
    k = (degree + 1) ** 2
    names = [sh_name(lvl, c) for lvl in range(degree + 1) for c in range(2 * lvl + 1)]
    sh = reader.float_block([attributes[name] for name in names]) if k > 1 else None
    if sh is None or sh.shape[0] != n:
        sh = np.empty((n, k, 3), np.float32)
        for i, name in enumerate(names):
            sh[:, i, :] = read_attribute(reader, attributes, name, 3, n, where)
    accessors = {name: int(v) for name, v in attributes.items() if isinstance(v, int)}
    return PrimitiveData(means, quats, scales, opac, sh, accessors)


def decode_targets(reader: AccessorReader, prim: dict[str, Any], n: int, where: str) -> list[dict[str, np.ndarray]]:
    """Each morph target's deltas: ``{"POSITION": [N,3], ROTATION: [N,4], SCALE: [N,3], OPACITY: [N]}``.

    Only attributes the target holds are present; targets of other attributes are ignored.
    """
    targets = prim.get("targets", [])
    if not isinstance(targets, list):
        raise FormatError("targets must be an array", path=reader.path, element=where, attribute="targets")
    out = []
    for j, tgt in enumerate(targets):
        w = f"{where}.targets[{j}]"
        if not isinstance(tgt, dict):
            raise FormatError("a morph target must be an object", path=reader.path, element=w)
        deltas = {}
        for name, comps in (("POSITION", 3), (ROTATION, 4), (SCALE, 3), (OPACITY, 1)):
            if name in tgt:
                arr = _check_shape(reader.read(tgt[name]), comps, n, name, w, reader.path)
                deltas[name] = arr[:, 0] if comps == 1 else arr
        out.append(deltas)
    return out
