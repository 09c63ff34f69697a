"""numpy ↔ ``Vt`` array conversion without Python loops (buffer protocol both ways).

``GfQuatf`` stores its imaginary part first, so a ``VtQuatfArray`` seen as numpy is
``[N, 4]`` **x, y, z, w**; the asset holds w, x, y, z. These helpers do the reordering.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pxr import Sdf, Vt

_VT_BY_TYPE: dict[str, tuple[Any, Any, tuple[int, ...]]] = {
    # sdf type name: (Vt array class, numpy dtype, trailing shape)
    "point3f[]": (Vt.Vec3fArray, np.float32, (3,)),
    "point3h[]": (Vt.Vec3hArray, np.float16, (3,)),
    "float3[]": (Vt.Vec3fArray, np.float32, (3,)),
    "half3[]": (Vt.Vec3hArray, np.float16, (3,)),
    "color3f[]": (Vt.Vec3fArray, np.float32, (3,)),
    "float[]": (Vt.FloatArray, np.float32, ()),
    "half[]": (Vt.HalfArray, np.float16, ()),
    "double[]": (Vt.DoubleArray, np.float64, ()),
    "int[]": (Vt.IntArray, np.int32, ()),
    "int64[]": (Vt.Int64Array, np.int64, ()),
    "uchar[]": (Vt.UCharArray, np.uint8, ()),
    "bool[]": (Vt.BoolArray, np.bool_, ()),
}

SDF_TYPES = {
    "point3f[]": Sdf.ValueTypeNames.Point3fArray,
    "point3h[]": Sdf.ValueTypeNames.Point3hArray,
    "float3[]": Sdf.ValueTypeNames.Float3Array,
    "half3[]": Sdf.ValueTypeNames.Half3Array,
    "color3f[]": Sdf.ValueTypeNames.Color3fArray,
    "float[]": Sdf.ValueTypeNames.FloatArray,
    "half[]": Sdf.ValueTypeNames.HalfArray,
    "double[]": Sdf.ValueTypeNames.DoubleArray,
    "int[]": Sdf.ValueTypeNames.IntArray,
    "int64[]": Sdf.ValueTypeNames.Int64Array,
    "uchar[]": Sdf.ValueTypeNames.UCharArray,
    "bool[]": Sdf.ValueTypeNames.BoolArray,
    "quatf[]": Sdf.ValueTypeNames.QuatfArray,
    "quath[]": Sdf.ValueTypeNames.QuathArray,
}


def to_vt(type_name: str, array: np.ndarray) -> Any:
    """A Vt array of ``type_name`` (e.g. ``"point3f[]"``) holding ``array`` (rows of the trailing shape).

    Quaternion types take ``[N, 4]`` w, x, y, z.
    """
    if type_name in ("quatf[]", "quath[]"):
        dtype = np.float32 if type_name == "quatf[]" else np.float16
        xyzw = np.ascontiguousarray(np.asarray(array)[:, [1, 2, 3, 0]].astype(dtype))
        cls = Vt.QuatfArray if type_name == "quatf[]" else Vt.QuathArray
        return cls.FromNumpy(xyzw)
    cls, dtype, tail = _VT_BY_TYPE[type_name]
    data = np.ascontiguousarray(np.asarray(array).astype(dtype, copy=False))
    if tail:
        data = data.reshape(-1, *tail)
    else:
        data = data.reshape(-1)
    return cls.FromNumpy(data)


def from_vt(value: Any, type_name: str) -> np.ndarray:
    """``value`` (a Vt array of ``type_name``) as a numpy array; quaternions as ``[N, 4]`` w, x, y, z.

    Half types come back as float16; the caller widens them.
    """
    if type_name in ("quatf[]", "quath[]"):
        xyzw = np.asarray(value)
        if xyzw.size == 0:
            return np.zeros((0, 4), np.float16 if type_name == "quath[]" else np.float32)
        return np.ascontiguousarray(xyzw.reshape(-1, 4)[:, [3, 0, 1, 2]])
    cls, dtype, tail = _VT_BY_TYPE[type_name]
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, *tail), dtype)
    return arr.reshape(-1, *tail) if tail else arr.reshape(-1)


EXTRA_TYPES = {
    np.dtype(np.float32): "float[]",
    np.dtype(np.float64): "double[]",
    np.dtype(np.int32): "int[]",
    np.dtype(np.int64): "int64[]",
    np.dtype(np.uint8): "uchar[]",
    np.dtype(np.bool_): "bool[]",
}
"""How a per-splat extra of each dtype is stored (flattened, with its shape in customData); any
other dtype is stored as its raw bytes in a uchar[] with the dtype recorded."""
