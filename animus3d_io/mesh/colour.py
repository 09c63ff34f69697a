"""The colour of each surface sample, from the part's :class:`~.source.ColourSource`, numpy only.

Colours come back display-encoded (sRGB) in [0, 1], which is what the asset's default colour space
``srgb_rec709_display`` holds:

- **texture**: the UV interpolated at the sample, then the bilinearly filtered texel (:mod:`.texture`).
  Texels are sRGB-encoded, as glTF and OBJ prescribe. A glTF ``baseColorFactor`` is linear, so it
  multiplies the texel in linear light: ``srgb(linear(texel) · factor)``.
- **vertex**: vertex colours interpolated barycentrically, as the stored 8-bit values (how viewers
  blend them). trimesh does not say whether a file's vertex colours were linear (glTF's ``COLOR_0``
  is, by its spec); they are taken as display values.
- **face**: the face's colour.
- **material**: the material's one colour (a glTF factor encoded to sRGB; an OBJ ``Kd`` as given).
- **default**: :data:`DEFAULT_GREY`.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from .sampling import interpolate
from .source import ColourSource
from .texture import bilinear, linear_to_srgb, srgb_to_linear

_T = TypeVar("_T")


def _set(value: _T | None, field: str) -> _T:
    """``value``, which ``source._colour`` sets with the colour kind; a missing one is a bug of ours, said so."""
    if value is None:
        raise RuntimeError(f"mesh colour source: kind set but its '{field}' is missing (a bug in animus3d_io.mesh)")
    return value


DEFAULT_GREY = 0.5
"""Colour of a mesh with no colour at all: mid grey, which is SH DC = 0 (``0.5 + C0 · 0``)."""


def sample_rgba(colour: ColourSource, faces: np.ndarray, face: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """RGBA at each sample.

    Args:
        colour: the part's colour source.
        faces: ``[F, 3]`` the part's vertex indices.
        face: ``[n]`` each sample's face (an index into ``faces``).
        bary: ``[n, 3]`` each sample's barycentric coordinates in its face.

    Returns:
        ``[n, 4]`` float64 display-encoded RGBA in [0, 1].
    """
    n = face.size
    if colour.kind == "texture":
        uv = interpolate(_set(colour.uv, "uv"), faces, face, bary)
        rgba = bilinear(_set(colour.image, "image"), uv) / 255.0
        if colour.factor is not None:
            rgba[:, :3] = linear_to_srgb(srgb_to_linear(rgba[:, :3]) * colour.factor[:3])
            rgba[:, 3] *= colour.factor[3]
        return rgba
    if colour.kind == "vertex":
        return interpolate(_set(colour.vertex_rgba, "vertex_rgba"), faces, face, bary) / 255.0
    if colour.kind == "face":
        return _set(colour.face_rgba, "face_rgba")[face].astype(np.float64) / 255.0
    if colour.kind == "material":
        return np.tile(_set(colour.rgba, "rgba"), (n, 1))
    out = np.full((n, 4), DEFAULT_GREY)
    out[:, 3] = 1.0
    return out
