"""Builds a glTF document and its single binary buffer from numpy arrays (no copies until write)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...activations import SH_C0
from ...errors import FormatError
from .accessors import NORMALIZED_DIVISORS, dequantize
from .container import BinaryLayout
from .names import BYTE, FLOAT, SHORT, UBYTE, USHORT

_NP_TO_COMPONENT = {np.dtype("f4"): FLOAT, np.dtype("i1"): BYTE, np.dtype("u1"): UBYTE,
                    np.dtype("i2"): SHORT, np.dtype("u2"): USHORT, np.dtype("u4"): 5125}
ARRAY_BUFFER = 34962
_TYPE_OF = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4"}


class DocumentBuilder:
    """A glTF JSON document under construction plus the layout of its one buffer."""

    def __init__(self, generator: str) -> None:
        self.layout = BinaryLayout()
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0", "generator": generator},
            "extensionsUsed": [],
            "scene": 0,
            "scenes": [{"nodes": []}],
            "nodes": [],
            "meshes": [],
            "accessors": [],
            "bufferViews": [],
        }

    def _add(self, kind: str, item: dict[str, Any]) -> int:
        self.doc.setdefault(kind, []).append(item)
        return len(self.doc[kind]) - 1

    def add_node(self, node: dict[str, Any]) -> int:
        """Append a node; returns its index."""
        return self._add("nodes", node)

    def add_mesh(self, mesh: dict[str, Any]) -> int:
        """Append a mesh; returns its index."""
        return self._add("meshes", mesh)

    def add_animation(self, animation: dict[str, Any]) -> int:
        """Append an animation; returns its index."""
        return self._add("animations", animation)

    def buffer_view(self, array: np.ndarray, stride: int | None = None, target: int | None = None) -> int:
        """A bufferView over ``array``'s bytes (C order)."""
        offset, length = self.layout.add(array)
        view: dict[str, Any] = {"buffer": 0, "byteOffset": offset, "byteLength": length}
        if stride is not None:
            view["byteStride"] = stride
        if target is not None:
            view["target"] = target
        return self._add("bufferViews", view)

    def accessor(
        self,
        array: np.ndarray,
        *,
        normalized: bool = False,
        min_max: bool = False,
        view: int | None = None,
        byte_offset: int = 0,
        count: int | None = None,
        components: int | None = None,
        vertex: bool = False,
    ) -> int:
        """An accessor over ``array`` ([count] or [count, c]); a new bufferView unless ``view`` is given.

        ``vertex`` marks a new bufferView as vertex data (target ARRAY_BUFFER).
        """
        arr = np.asarray(array)
        comps = components or (1 if arr.ndim == 1 else arr.shape[1])
        ctype = _NP_TO_COMPONENT.get(arr.dtype.newbyteorder("=") if arr.dtype.byteorder == ">" else arr.dtype)
        if ctype is None:
            raise FormatError(f"no glTF component type for dtype {arr.dtype}", value=str(arr.dtype))
        if view is None:
            elem = arr.dtype.itemsize * comps
            if vertex and elem % 4:
                # vertex attributes must start on 4-byte boundaries: pad each element, set byteStride
                stride = elem + (-elem) % 4
                padded = np.zeros((arr.shape[0], stride // arr.dtype.itemsize), dtype=arr.dtype)
                padded[:, :comps] = arr.reshape(arr.shape[0], comps)
                view = self.buffer_view(padded, stride=stride, target=ARRAY_BUFFER)
            else:
                view = self.buffer_view(arr, target=ARRAY_BUFFER if vertex else None)
        acc: dict[str, Any] = {
            "bufferView": view,
            "componentType": ctype,
            "count": int(count if count is not None else arr.shape[0]),
            "type": _TYPE_OF[comps],
        }
        if byte_offset:
            acc["byteOffset"] = byte_offset
        if normalized:
            acc["normalized"] = True
        if min_max:
            flat = arr.reshape(arr.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        return self._add("accessors", acc)


def quantize_signed(values: np.ndarray, encoding: str) -> tuple[np.ndarray, np.ndarray]:
    """Normalized signed integers (``short`` or ``byte``) and their dequantized float32 values."""
    ctype, dtype = (SHORT, np.int16) if encoding == "short" else (BYTE, np.int8)
    scale = NORMALIZED_DIVISORS[ctype]
    raw = np.clip(np.rint(values.astype(np.float64) * scale), -scale, scale).astype(dtype)
    return raw, dequantize(raw, ctype, True)


def quantize_unit(values: np.ndarray, encoding: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Normalized unsigned integers of values in [0, 1]; FormatError naming the first value outside."""
    ctype, dtype = (USHORT, np.uint16) if encoding == "ushort" else (UBYTE, np.uint8)
    v = values.astype(np.float64)
    bad = ~((v >= 0) & (v <= 1))
    if bad.any():
        i = int(np.argwhere(bad)[0][0])
        row = values[i].tolist()
        raise FormatError(
            f"cannot store as normalized {encoding} ({int(bad.sum())} values outside [0, 1]); use {what}=float",
            element=what, index=i, value=row,
        )
    scale = NORMALIZED_DIVISORS[ctype]
    raw = np.rint(v * scale).astype(dtype)
    return raw, dequantize(raw, ctype, True)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """The sRGB transfer function's inverse, float64 in [0, 1]."""
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(lin: np.ndarray) -> np.ndarray:
    return np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)


# sRGB values at which rint(255 · linear(srgb)) steps from k to k+1 (k = 0..254), and a 4096-cell
# index over [0, 1]: the steps are more than 1/4096 apart, so each cell holds at most one of them.
_SRGB_STEPS = _linear_to_srgb((np.arange(255) + 0.5) / 255.0)
_CELLS = 4096
_CELL_BASE = np.searchsorted(_SRGB_STEPS, np.arange(_CELLS) / _CELLS, side="left").astype(np.uint8)
_CELL_STEP = np.where(
    (_CELL_BASE < 255) & (_SRGB_STEPS[np.minimum(_CELL_BASE, 254)] < (np.arange(_CELLS) + 1) / _CELLS),
    _SRGB_STEPS[np.minimum(_CELL_BASE, 254)],
    np.inf,
)


def srgb_levels(c: np.ndarray) -> np.ndarray:
    """``rint(255 · linear(c))`` as uint8 for sRGB values c in [0, 1], by table lookup (exact)."""
    cell = np.minimum((c * _CELLS).astype(np.int32), _CELLS - 1)
    return _CELL_BASE[cell] + (_CELL_STEP[cell] < c)


def color_fallback(dc: np.ndarray, opacities: np.ndarray, color_space: str) -> np.ndarray:
    """``[N, 4]`` uint8 linear RGBA: clamp(0.5 + C0·DC) decoded to linear, alpha = opacity.

    The clamp is what COLOR_0 means (a displayable colour); the SH attributes keep the real values.
    The sRGB decode is a lookup of the 255 step points, i.e. ``rint(255 · linear(c))`` without a
    power per value.
    """
    n = dc.shape[0]
    out = np.empty((n, 4), np.uint8)
    rgb = np.clip(0.5 + SH_C0 * dc.astype(np.float64), 0.0, 1.0)
    if color_space == "srgb_rec709_display":
        out[:, :3] = srgb_levels(rgb)
    else:
        out[:, :3] = np.rint(rgb * 255.0)
    out[:, 3] = np.rint(np.clip(opacities.astype(np.float64), 0.0, 1.0) * 255.0)
    return out
