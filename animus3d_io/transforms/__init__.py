"""Pure asset → asset transforms: coordinate-frame changes, similarities, exact SH rotation.

>>> from animus3d_io.transforms import convert_frame
>>> gltf_asset = convert_frame(asset, "RUB")      # doctest: +SKIP
"""

from .frames import (
    Similarity,
    TransformedMotion,
    convert_frame,
    transform_asset,
    transform_baked,
    transform_motion,
    transform_quats,
    transform_quats_xyzw,
    transform_splats,
    untransform_baked,
)
from .sh_rotation import rotate_sh, sh_basis, sh_rotation_blocks, sh_rotation_matrix

__all__ = [
    "Similarity",
    "TransformedMotion",
    "convert_frame",
    "rotate_sh",
    "sh_basis",
    "sh_rotation_blocks",
    "sh_rotation_matrix",
    "transform_asset",
    "transform_baked",
    "transform_motion",
    "transform_quats",
    "transform_quats_xyzw",
    "transform_splats",
    "untransform_baked",
]
