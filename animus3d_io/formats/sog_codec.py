"""SOG quantisation in numpy: splats ↔ the RGBA texels of the SOG images and the codebooks of ``meta.json``.

Texel i of every per-splat image (row-major from the top left) belongs to splat i:

===================  =====================================================================================
``means_l/u``        R, G, B: low / high byte of 16 bits per axis over ``means.mins..maxs`` of
                     ``u = sign(x)·ln(1 + |x|)``; x = sign(u)·(e^|u| − 1)
``quats``            R, G, B: the three smaller components, in w, x, y, z order, each
                     ``255·(c·√2·0.5 + 0.5)``; A: 252 + index of the largest (made positive)
``scales``           R, G, B: codebook indices of log σ per axis (version 1: a linear map per axis)
``sh0``              R, G, B: codebook indices of the DC coefficients; A: round(255·α) (version 1:
                     linear maps per channel, A the opacity logit)
``shN_labels``       R, G: low and high byte of the splat's palette entry
``shN_centroids``    64 entries per row, each ``coeffs`` texels wide (3, 8 or 15 for SH degree 1..3):
                     texel j of an entry holds the codebook indices of coefficient j+1 of R, G and B
===================  =====================================================================================

Functions here do no I/O; :mod:`animus3d_io.formats.sog` reads and writes the files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..activations import log_scale, sigmoid
from ..errors import FormatError
from ..splats import Splats
from .clustering import codebook_1d, kmeans
from .sog_meta import CODEBOOK_SIZE, MAX_PALETTE, SH_COEFFS, SogMeta
from .value_checks import unit_quats

_T = TypeVar("_T")

QUAT_TAGS = range(252, 256)
"""Alpha values of ``quats``: 252 + the index (w, x, y, z) of the largest component."""

PALETTE_ROW = 64
"""SH palette entries per row of the centroid image."""

V1_PALETTE_WIDTHS = {192: 1, 512: 2, 960: 3}
"""Version 1 has no ``bands``: the centroid image's width gives the SH degree."""

_OTHERS = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
"""The three components stored for each largest one."""


def texture_size(n: int) -> tuple[int, int]:
    """``(width, height)`` of the per-splat images for n splats, as splat-transform 3.10 lays them out
    (both multiples of 4, at least 4)."""
    width = max(4, math.ceil(math.sqrt(n) / 4) * 4)
    height = max(4, math.ceil(n / width / 4) * 4)
    return width, height


def palette_size(n: int) -> int:
    """splat-transform's SH palette size for n splats: ``min(64, 2^⌊log2(n/1024)⌋)·1024``, at most n."""
    if n <= 0:
        return 0
    return int(min(min(64.0, 2.0 ** math.floor(math.log2(n / 1024))) * 1024, n))


def log_transform(x: np.ndarray) -> np.ndarray:
    """``sign(x)·ln(1 + |x|)`` in float64."""
    v = np.asarray(x, np.float64)
    return np.sign(v) * np.log1p(np.abs(v))


def inverse_log_transform(u: np.ndarray) -> np.ndarray:
    """``sign(u)·(e^|u| − 1)`` in float64."""
    return np.sign(u) * np.expm1(np.abs(u))


# -------------------------------------------------------------------------------------------- decode
@dataclass(frozen=True)
class Images:
    """The decoded images, ``[H, W, 4]`` uint8 each; ``sh_n`` is ``(centroids, labels)`` or None."""

    means_l: np.ndarray
    means_u: np.ndarray
    quats: np.ndarray
    scales: np.ndarray
    sh0: np.ndarray
    sh_n: tuple[np.ndarray, np.ndarray] | None = None


def _texels(image: np.ndarray, n: int) -> np.ndarray:
    return image.reshape(-1, 4)[:n]


def _located(path: Path, image: str, bad: np.ndarray, values: np.ndarray, message: str) -> FormatError:
    rows = np.flatnonzero(bad)
    row = int(rows[0])
    value = values[row]
    return FormatError(
        f"{message} ({rows.size} splat{'s' if rows.size != 1 else ''} in all)",
        path=path,
        element=image,
        index=row,
        value=value.tolist() if np.ndim(value) else int(value),
    )


def _given(value: _T | None, path: Path, pointer: str) -> _T:
    """``value``, which ``parse_meta`` always sets for this version; else the located error of its absence."""
    if value is None:
        raise FormatError(f"meta.json {pointer}: missing (this SOG version needs it)", path=path, element="meta.json")
    return value


def decode_quats(texels: np.ndarray, path: Path, image: str) -> np.ndarray:
    """``[N, 4]`` float32 (w, x, y, z) of ``quats`` texels ``[N, 4]``; an alpha outside 252..255 is an error."""
    tag = texels[:, 3].astype(np.int64)
    bad = (tag < QUAT_TAGS.start) | (tag >= QUAT_TAGS.stop)
    if bad.any():
        raise _located(path, image, bad, texels, "alpha must be 252..255 (252 + the largest component's index)")
    largest = tag - QUAT_TAGS.start
    n = texels.shape[0]
    small = (texels[:, :3].astype(np.float64) / 255.0 * 2.0 - 1.0) / math.sqrt(2.0)
    q = np.empty((n, 4), np.float64)
    q[np.arange(n)[:, None], _OTHERS[largest]] = small
    q[np.arange(n), largest] = np.sqrt(np.maximum(0.0, 1.0 - np.einsum("ij,ij->i", small, small)))
    return unit_quats(q.astype(np.float32), path=path, element=image, attribute="quats")


def decode_means(meta: SogMeta, lo: np.ndarray, hi: np.ndarray, path: Path) -> np.ndarray:
    """``[N, 3]`` float32 positions of the ``means_l``/``means_u`` texels ``[N, 4]``."""
    mins, maxs = _given(meta.means.mins, path, "/means/mins"), _given(meta.means.maxs, path, "/means/maxs")
    span = np.where(maxs - mins != 0, maxs - mins, 1.0)  # splat-transform: `maxs - mins || 1`
    v = lo[:, :3].astype(np.float64) + 256.0 * hi[:, :3].astype(np.float64)
    return inverse_log_transform(mins + span * (v / 65535.0)).astype(np.float32)


def _linear(attr_mins: np.ndarray, attr_maxs: np.ndarray, data: np.ndarray) -> np.ndarray:
    return attr_mins + (attr_maxs - attr_mins) * (data.astype(np.float64) / 255.0)


def decode_palette(meta: SogMeta, centroids: np.ndarray, path: Path, image: str) -> tuple[np.ndarray, int]:
    """``([P, coeffs, 3] float64 coefficients, degree)`` of the SH palette image ``[H, W, 4]``."""
    height, width = centroids.shape[:2]
    degree = meta.sh_degree if meta.version == 2 else V1_PALETTE_WIDTHS.get(width, 0)
    if degree == 0:
        raise FormatError(
            f"width {width}: a version-1 SH palette image is 192, 512 or 960 wide (SH degree 1, 2 or 3)",
            path=path,
            element=image,
        )
    coeffs = SH_COEFFS[degree]
    entries = centroids[:, :, :3].reshape(height * PALETTE_ROW, coeffs, 3)
    attr = _given(meta.sh_n, path, "/shN")
    if attr.codebook is not None:
        return attr.codebook[entries], degree
    mins, maxs = _given(attr.mins, path, "/shN/mins"), _given(attr.maxs, path, "/shN/maxs")
    return _linear(mins[0], maxs[0], entries), degree


def _all_finite(values: np.ndarray) -> bool:
    """No NaN or ±Inf in ``values`` (``min`` and ``max`` propagate NaN): two reductions, no mask."""
    return values.size == 0 or bool(np.isfinite(values.min()) and np.isfinite(values.max()))


def _check_finite(path: Path, image: str, values: np.ndarray, what: str) -> None:
    """Raise the located error of the first splat whose ``values`` (``[N, ...]``) are not all finite."""
    if _all_finite(values):
        return
    rows = values.reshape(values.shape[0], -1)
    finite = np.isfinite(rows).all(axis=1)
    raise _located(path, image, ~finite, rows, f"{what} overflows float32")


def decode(meta: SogMeta, images: Images, path: Path, names: dict[str, str]) -> Splats:
    """The splats of a SOG: ``meta`` and its decoded ``images`` (each already checked to hold N texels).

    Args:
        meta: the checked ``meta.json``.
        images: the decoded images.
        path: named by every error.
        names: the image names (``"quats"`` → ``"quats.webp"``) for the errors.

    Raises:
        FormatError: a quaternion tag outside 252..255, or an SH label beyond the palette; located by
            image and splat index.
    """
    n = meta.count
    means = decode_means(meta, _texels(images.means_l, n), _texels(images.means_u, n), path)
    quats = decode_quats(_texels(images.quats, n), path, names["quats"])
    s, c = _texels(images.scales, n), _texels(images.sh0, n)
    if meta.version == 2:
        log_sigma = _given(meta.scales.codebook, path, "/scales/codebook")[s[:, :3]]
        dc = _given(meta.sh0.codebook, path, "/sh0/codebook")[c[:, :3]]
        opacities = c[:, 3].astype(np.float32) / np.float32(255.0)
    else:
        scale_range = _given(meta.scales.mins, path, "/scales/mins"), _given(meta.scales.maxs, path, "/scales/maxs")
        log_sigma = _linear(*scale_range, s[:, :3])
        linear = _linear(_given(meta.sh0.mins, path, "/sh0/mins"), _given(meta.sh0.maxs, path, "/sh0/maxs"), c)
        dc, opacities = linear[:, :3], sigmoid(linear[:, 3])
    with np.errstate(over="ignore"):
        scales = np.exp(log_sigma).astype(np.float32)
    if not np.isfinite(scales).all():
        bad = ~np.isfinite(scales).all(axis=1)
        raise _located(path, names["scales"], bad, s[:, :3], "log σ of these indices overflows float32 σ")
    palette, label = None, None
    if images.sh_n is not None:
        palette64, degree = decode_palette(meta, images.sh_n[0], path, names["shN_centroids"])
        labels = _texels(images.sh_n[1], n)
        label = labels[:, 0].astype(np.intp) + 256 * labels[:, 1].astype(np.intp)
        limit = min(palette64.shape[0], meta.palette if meta.palette is not None else palette64.shape[0])
        bad = label >= limit
        if bad.any():
            raise _located(
                path,
                names["shN_labels"],
                bad,
                label,
                f"an SH label must be below the palette size {limit} (shN.count and the centroid image's rows)",
            )
        # converted once per entry, then gathered (the same values); a slot for the DC in front makes each
        # gathered row a whole contiguous row of ``sh`` (three times as fast as gathering into ``sh[:, 1:]``)
        palette = np.zeros((palette64.shape[0], 1 + palette64.shape[1], 3), np.float32)
        palette[:, 1:, :] = palette64
    sh = np.empty((n, 1 if palette is None else palette.shape[1], 3), np.float32)
    if palette is not None and label is not None:
        np.take(palette, label, axis=0, out=sh, mode="clip")  # labels checked above
    sh[:, 0, :] = dc
    _check_finite(path, names["means_l"], means, "the position")
    _check_finite(path, names["sh0"], sh[:, 0, :], "the DC coefficient")
    if palette is not None and not _all_finite(palette[:, 1:]):  # every SH value is a palette entry's
        _check_finite(path, names["shN_labels"], sh[:, 1:, :], "an SH coefficient")
    return Splats(means=means, quats=quats, scales=scales, opacities=opacities, sh=sh)


# -------------------------------------------------------------------------------------------- encode
@dataclass(frozen=True)
class Encoded:
    """A SOG ready to be written: ``images`` (name → ``[H, W, 4]`` uint8, in file order) and ``meta``."""

    images: dict[str, np.ndarray]
    meta: dict[str, Any]


def _image(width: int, height: int, texels: np.ndarray) -> np.ndarray:
    out = np.zeros((width * height, 4), np.uint8)
    out[:, 3] = 255
    out[: texels.shape[0], : texels.shape[1]] = texels
    return out.reshape(height, width, 4)


def encode_means(means: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[float], list[float]]:
    """``(low texels, high texels, mins, maxs)`` of positions ``[N, 3]``: 16 bits per axis of the log transform."""
    u = log_transform(means)
    if u.shape[0] == 0:
        return np.zeros((0, 4), np.uint8), np.zeros((0, 4), np.uint8), [0.0] * 3, [0.0] * 3
    mins, maxs = u.min(axis=0), u.max(axis=0)
    span = maxs - mins
    q = np.where(span > 0, np.rint((u - mins) / np.where(span > 0, span, 1.0) * 65535.0), 0.0)
    q = np.clip(q, 0, 65535).astype(np.uint32)
    alpha = np.full((u.shape[0], 1), 255, np.uint8)
    lo = np.concatenate([(q & 0xFF).astype(np.uint8), alpha], axis=1)
    hi = np.concatenate([(q >> 8).astype(np.uint8), alpha], axis=1)
    return lo, hi, [float(v) for v in mins], [float(v) for v in maxs]


def encode_quats(quats: np.ndarray) -> np.ndarray:
    """``[N, 4]`` uint8 texels of unit quaternions ``[N, 4]`` (w, x, y, z)."""
    q = np.asarray(quats, np.float64)
    n = q.shape[0]
    q = q / np.where((norm := np.linalg.norm(q, axis=1, keepdims=True)) > 0, norm, 1.0)
    largest = np.argmax(np.abs(q), axis=1)
    q = q * np.where(q[np.arange(n), largest] < 0, -1.0, 1.0)[:, None] * math.sqrt(2.0)
    small = q[np.arange(n)[:, None], _OTHERS[largest]]
    texels = np.empty((n, 4), np.uint8)
    texels[:, :3] = np.clip(np.rint(255.0 * (small * 0.5 + 0.5)), 0, 255).astype(np.uint8)
    texels[:, 3] = (QUAT_TAGS.start + largest).astype(np.uint8)
    return texels


def encode_sh_rest(
    rest: np.ndarray, palette: int, iterations: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The SH palette of ``rest`` ``[N, coeffs, 3]``.

    Returns:
        ``(centroid image, label texels [N, 4], codebook [256], number of palette entries)``.
    """
    n, coeffs, _ = rest.shape
    points = rest.reshape(n, coeffs * 3)
    centroids, labels = kmeans(points, palette, iterations=iterations, seed=seed, desc="SOG: SH palette")
    entries = centroids.shape[0]
    book, codes = codebook_1d(centroids.reshape(entries, coeffs, 3), CODEBOOK_SIZE)
    rows = max(1, math.ceil(entries / PALETTE_ROW))
    image = np.zeros((rows * PALETTE_ROW, coeffs, 4), np.uint8)
    image[:, :, 3] = 255
    image[:entries, :, :3] = codes
    lab = np.zeros((n, 4), np.uint8)
    lab[:, 0] = (labels & 0xFF).astype(np.uint8)
    lab[:, 1] = (labels >> 8).astype(np.uint8)
    lab[:, 3] = 255
    return image.reshape(rows, PALETTE_ROW * coeffs, 4), lab, book, entries


def encode(splats: Splats, *, iterations: int, palette: int | None, seed: int, generator: str) -> Encoded:
    """Quantise splats (in file order) into SOG version 2 images and ``meta.json`` (without our record).

    Args:
        splats: N splats, SH degree 0..3.
        iterations: k-means iterations for the SH palette.
        palette: SH palette size (≤ 65,536), or None for splat-transform's rule (:func:`palette_size`).
        seed: seed of the k-means initialisation.
        generator: ``asset.generator``.
    """
    n = splats.count
    width, height = texture_size(n)
    lo, hi, mins, maxs = encode_means(splats.means)
    log_sigma = log_scale(splats.scales).astype(np.float64)
    scale_book, scale_codes = codebook_1d(log_sigma, CODEBOOK_SIZE)
    dc_book, dc_codes = codebook_1d(splats.sh[:, 0, :].astype(np.float64), CODEBOOK_SIZE)
    alpha = np.clip(np.rint(splats.opacities.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    images = {
        "means_l.webp": _image(width, height, lo),
        "means_u.webp": _image(width, height, hi),
        "quats.webp": _image(width, height, encode_quats(splats.quats)),
        "scales.webp": _image(width, height, scale_codes),
        "sh0.webp": _image(width, height, np.concatenate([dc_codes, alpha[:, None]], axis=1)),
    }
    meta: dict[str, Any] = {
        "version": 2,
        "asset": {"generator": generator},
        "count": n,
        "means": {"mins": mins, "maxs": maxs, "files": ["means_l.webp", "means_u.webp"]},
        "scales": {"codebook": [float(v) for v in scale_book], "files": ["scales.webp"]},
        "quats": {"files": ["quats.webp"]},
        "sh0": {"codebook": [float(v) for v in dc_book], "files": ["sh0.webp"]},
    }
    degree = splats.sh_degree
    if degree > 0 and n > 0:
        size = palette_size(n) if palette is None else min(palette, MAX_PALETTE)
        centroids, labels, book, entries = encode_sh_rest(splats.sh[:, 1:, :], max(1, size), iterations, seed)
        images["shN_centroids.webp"] = centroids
        images["shN_labels.webp"] = _image(width, height, labels)
        meta["shN"] = {
            "count": entries,
            "bands": degree,
            "codebook": [float(v) for v in book],
            "files": ["shN_centroids.webp", "shN_labels.webp"],
        }
    return Encoded(images, meta)
