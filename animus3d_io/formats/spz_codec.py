"""SPZ's per-attribute quantisation, in numpy: splat arrays to the stored bytes and back.

SPZ (Niantic's compressed splat format) stores each attribute as a block of small integers. The
layouts below are the format's, as its reference library (``nianticlabs/spz``, ``load-spz.cc``) and
its README define them; the code is ours. Everything here is pure numpy on whole arrays: no file
structure (that is :mod:`.spz_container`) and no frames (that is :mod:`.spz`).

==============  ======================  ==========================================================
attribute       stored                  decoded value
==============  ======================  ==========================================================
position        3 × int24 (LE, signed)  ``i · 2^-fractional_bits`` per axis
alpha           u8                      ``α = b / 255`` (the writer stores ``round(255 · α)``)
colour          3 × u8                  ``DC = (b / 255 − 0.5) / 0.15`` (not SH_C0: room beyond 0..1)
scale           3 × u8                  ``log σ = b / 16 − 10``
rotation v3+    u32 "smallest three"    2-bit index of the largest component, then three 10-bit
                                        (sign + 9-bit magnitude ``m``) components ``± m/511 · √½``
rotation v2     3 × u8                  ``x, y, z = b / 127.5 − 1``, ``w = √(1 − x² − y² − z²)``
SH (degree ≥1)  u8 per coefficient      ``(b − 128) / 128``; coefficient-major, channel-inner
==============  ======================  ==========================================================

Quaternions are ``x, y, z, w`` inside SPZ; these functions take and return ours, ``w, x, y, z``.
Each encoder also returns which values lay outside what the format can hold (and were clamped), so
that the writer can report them instead of clamping silently.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

POSITION_BYTES = 9
"""Bytes per splat of the position block (three signed 24-bit integers)."""
INT24_MIN, INT24_MAX = -(1 << 23), (1 << 23) - 1
"""The range of a stored position component, in units of ``2^-fractional_bits``."""
SCALE_OFFSET, SCALE_STEPS = 10.0, 16.0
"""``byte = round((log σ + 10) · 16)``: log σ from −10 to 5.9375 in steps of 1/16."""
COLOR_SCALE = 0.15
"""``byte = round(DC · 0.15 · 255 + 127.5)``: DC from −3.33 to +3.33 (colour −0.44 .. 1.44)."""
SQRT1_2 = math.sqrt(0.5)
"""The largest magnitude of a quaternion's three smaller components (scale of the 9-bit magnitudes)."""
ROTATION_MAG = (1 << 9) - 1
"""The largest 9-bit magnitude of a smallest-three component."""
CHUNK_ROWS = 1 << 11
"""Splats encoded per pass of :func:`encode_sh`: its float64 and int16 temporaries (1 MiB at degree 3) stay in
cache, which makes the pass about twice as fast as whole-array arithmetic."""
THREADS = max(1, min(4, os.cpu_count() or 1))
"""Threads :func:`encode_sh` runs on (numpy releases the GIL inside each operation)."""
SH_DIMS = (0, 3, 8, 15, 24)
"""Coefficients per colour channel above DC, by SH degree 0..4 (SPZ goes up to degree 4)."""


def round_half_away(x: np.ndarray) -> np.ndarray:
    """``std::round``: to the nearest integer, halves away from zero (float64 in, float64 out)."""
    return np.trunc(x + np.copysign(0.5, x))


def _lut(values: np.ndarray) -> np.ndarray:
    """A ``[256]`` float32 table of what each byte decodes to (computed in float64, rounded once)."""
    return np.asarray(values, np.float64).astype(np.float32)


_SCALE_LUT = _lut(np.exp(np.arange(256) / SCALE_STEPS - SCALE_OFFSET))
_ALPHA_LUT = _lut(np.arange(256) / 255.0)
_COLOR_LUT = _lut((np.arange(256) / 255.0 - 0.5) / COLOR_SCALE)
_SH_LUT = _lut((np.arange(256) - 128.0) / 128.0)


def _clamped_u8(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rounded values as uint8, and where the rounded value left 0..255 (clamped)."""
    r = round_half_away(values)
    outside = (r < 0) | (r > 255)
    return np.clip(r, 0, 255).astype(np.uint8), outside


# ----------------------------------------------------------------------------------------- positions
def position_limit(fractional_bits: int) -> float:
    """The largest ``|coordinate|`` a position block with ``fractional_bits`` holds: ``(2²³ − ½) · 2^-fb``."""
    return (INT24_MAX + 0.5) / float(1 << fractional_bits)


def encode_positions(means: np.ndarray, fractional_bits: int) -> tuple[np.ndarray, np.ndarray]:
    """``means`` ``[N, 3]`` as the position block.

    Returns:
        ``([N, 9] uint8, [N, 3] bool)``: the block, and where a coordinate lies beyond
        ±:func:`position_limit` (it would wrap around in 24 bits; the caller must refuse it).
    """
    fixed = round_half_away(np.asarray(means, np.float64) * float(1 << fractional_bits))
    outside = (fixed < INT24_MIN) | (fixed > INT24_MAX)
    ints = np.clip(fixed, INT24_MIN, INT24_MAX).astype("<i4")
    block = ints.reshape(-1, 1).view(np.uint8)[:, :3]  # the low three bytes of each little-endian int32
    return np.ascontiguousarray(block).reshape(len(ints), POSITION_BYTES), outside


def decode_positions(block: np.ndarray, fractional_bits: int) -> np.ndarray:
    """The position block (``N·9`` uint8) as ``[N, 3]`` float32 (exact: ``i · 2^-fb`` fits a float32)."""
    b = np.asarray(block, np.uint8).reshape(-1, 3).astype(np.int32)
    raw = b[:, 0] | (b[:, 1] << 8) | (b[:, 2] << 16)
    signed = (raw ^ 0x800000) - 0x800000  # sign-extend 24 bits
    return (signed.astype(np.float64) / float(1 << fractional_bits)).astype(np.float32).reshape(-1, 3)


# -------------------------------------------------------------------------------- scales, alpha, colour
def encode_scales(scales: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear σ ``[N, 3]`` as u8 of ``(log σ + 10) · 16``; also where log σ left [−10, 5.9375] (clamped)."""
    with np.errstate(divide="ignore"):  # σ = 0: log is −inf, clamped to byte 0 (and reported)
        log = np.log(np.asarray(scales, np.float64))
    return _clamped_u8((log + SCALE_OFFSET) * SCALE_STEPS)


def decode_scales(block: np.ndarray) -> np.ndarray:
    """The scale block (``N·3`` uint8) as linear σ ``[N, 3]`` float32."""
    return _SCALE_LUT[np.asarray(block, np.uint8).reshape(-1, 3)]


def encode_alphas(opacities: np.ndarray) -> np.ndarray:
    """α ``[N]`` in [0, 1] as u8 ``round(255 · α)`` (sigmoid of the logit, as the reference stores it)."""
    return np.clip(round_half_away(np.asarray(opacities, np.float64) * 255.0), 0, 255).astype(np.uint8)


def decode_alphas(block: np.ndarray) -> np.ndarray:
    """The alpha block (``N`` uint8) as α ``[N]`` float32."""
    return _ALPHA_LUT[np.asarray(block, np.uint8).reshape(-1)]


def encode_colors(dc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SH DC ``[N, 3]`` as u8 ``DC · 0.15 · 255 + 127.5``; also where DC left ±3.33 (clamped)."""
    return _clamped_u8(np.asarray(dc, np.float64) * (COLOR_SCALE * 255.0) + 127.5)


def decode_colors(block: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """The colour block (``N·3`` uint8) as SH DC ``[N, 3]`` float32 (into ``out``, ``[N, 3]`` float32, if given)."""
    codes = np.asarray(block, np.uint8).reshape(-1, 3)
    if out is None:
        return _COLOR_LUT[codes]
    out[...] = _COLOR_LUT[codes]
    return out


# ------------------------------------------------------------------------------------------------- SH
def sh_bucket(bits: int) -> int:
    """The quantisation step, in 1/128 units, of SH stored with ``bits`` bits (1..8): ``2^(8 − bits)``."""
    if not 1 <= bits <= 8:
        raise ValueError(f"SH bits {bits!r}: must be 1..8")
    return 1 << (8 - bits)


def sh_error_bound(bits: int) -> float:
    """The largest ``|decoded − value|`` of an SH coefficient inside the range, stored with ``bits`` bits.

    Rounding to 1/128 costs up to 0.5/128, rounding to a bucket of ``b = 2^(8 − bits)`` up to ``⌊b/2⌋/128``.
    """
    return (sh_bucket(bits) // 2 + 0.5) / 128.0


def encode_sh(rest: np.ndarray, sh1_bits: int = 5, sh_rest_bits: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """SH above DC ``[N, D, 3]`` (D = 3, 8, 15 or 24) as ``[N, 3·D]`` u8, coefficient-major.

    Each value becomes ``round(x · 128) + 128``, rounded to the nearest multiple of the bucket of its
    band (``sh1_bits`` for degree 1, ``sh_rest_bits`` above; 0 stays on a bucket centre), then clamped
    to 0..255. The reference quantises this way so that the bytes compress better; reading needs no
    bit counts.

    The rounding is done in float64 (exact for float32 input: it is ``std::round``'s), the bucketing in
    int16 (``(q + b/2) & ~(b − 1)``, which is the reference's ``(q + b/2) / b · b`` for the power-of-two
    bucket ``b``), in chunks of :data:`CHUNK_ROWS` splats that stay in cache.

    Returns:
        ``([N, 3·D] uint8, [N, D, 3] bool)``: the block, and where a coefficient lay outside
        [−1, 127/128] by more than half a step (clamped).
    """
    rest = np.asarray(rest)
    n, width = len(rest), int(np.prod(rest.shape[1:], dtype=np.int64))
    flat = rest.reshape(n, width)
    codes = np.empty((n, width), np.uint8)
    outside = np.zeros((n, width), bool)  # filled only for the chunks that hold a clamped value
    bucket = np.full(width, sh_bucket(sh_rest_bits), np.int16)
    bucket[: min(width, 9)] = sh_bucket(sh1_bits)  # degree 1: the first 3 coefficients × 3 channels
    offset, mask = 128 + bucket // 2, ~(bucket - 1)
    share = -(-n // THREADS // CHUNK_ROWS) * CHUNK_ROWS or CHUNK_ROWS  # rows per thread, whole chunks
    with ThreadPoolExecutor(THREADS) as pool:  # numpy releases the GIL; each thread writes rows of its own
        list(
            pool.map(
                lambda a: _encode_sh_rows(flat, codes, outside, a, min(a + share, n), offset, mask), range(0, n, share)
            )
        )
    return codes, outside.reshape(rest.shape)


def _encode_sh_rows(
    flat: np.ndarray,
    codes: np.ndarray,
    outside: np.ndarray,
    first: int,
    end: int,
    offset: np.ndarray,
    mask: np.ndarray,
) -> None:
    """Rows ``first..end`` of :func:`encode_sh`, :data:`CHUNK_ROWS` at a time in scratch buffers of their own."""
    width = flat.shape[1]
    rows = min(CHUNK_ROWS, max(end - first, 1))
    x, half = np.empty((2, rows, width), np.float64)
    q = np.empty((rows, width), np.int16)
    for start in range(first, end, rows):
        stop = min(start + rows, end)
        xs, hs, qs = x[: stop - start], half[: stop - start], q[: stop - start]
        np.multiply(flat[start:stop], 128.0, out=xs, dtype=np.float64)  # exact for float32 input
        np.copysign(0.5, xs, out=hs)
        np.add(xs, hs, out=xs)
        np.trunc(xs, out=xs)  # round_half_away(x · 128)
        if xs.size and (xs.min() < -128.0 or xs.max() > 127.0):
            clamped = outside[start:stop]
            np.less(xs, -128.0, out=clamped)
            clamped |= xs > 127.0
            np.clip(xs, -129.0, 128.0, out=xs)  # still outside 0..255 after + 128, but fits int16
        qs[...] = xs
        qs += offset
        qs &= mask  # the multiple of the bucket below q + b/2: C's (q + b/2) / b * b for q + b/2 >= 0
        np.clip(qs, 0, 255, out=qs)
        codes[start:stop] = qs


def decode_sh(block: np.ndarray, n: int, degree: int, out: np.ndarray | None = None) -> np.ndarray:
    """The SH block (``N·3·D`` uint8) as ``[N, D, 3]`` float32, D = :data:`SH_DIMS` ``[degree]``.

    ``(b − 128) / 128`` is computed as ``b · 2⁻⁷ − 1`` in float32, exactly (the table's values), into
    ``out`` (``[N, D, 3]`` float32, any strides) if given.
    """
    codes = np.asarray(block, np.uint8).reshape(n, SH_DIMS[degree], 3)
    if out is None:
        out = np.empty(codes.shape, np.float32)
    np.multiply(codes, np.float32(1.0 / 128.0), out=out, dtype=np.float32)
    out -= np.float32(1.0)
    return out


# ------------------------------------------------------------------------------------------ rotations
_XYZW = [1, 2, 3, 0]
_WXYZ = [3, 0, 1, 2]


def encode_rotations(quats: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[N, 4]`` (w, x, y, z) as the smallest-three block ``[N, 4]`` uint8 (v3 and v4).

    In SPZ's x, y, z, w order, the index of the largest magnitude goes in the top two bits; the
    quaternion is negated if that component is negative (q and −q are the same rotation), and the
    other three, in order, each take 10 bits: a sign bit and ``round(511 · |c| / √½)``.
    """
    q = np.asarray(quats, np.float64)[:, _XYZW]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    n = len(q)
    largest = np.argmax(np.abs(q), axis=1)
    negate = q[np.arange(n), largest] < 0
    comp = largest.astype(np.uint32)
    for i in range(4):
        keep = largest != i
        negbit = ((q[:, i] < 0) ^ negate).astype(np.uint32)
        mag = np.minimum(np.floor(ROTATION_MAG * (np.abs(q[:, i]) / SQRT1_2) + 0.5), ROTATION_MAG).astype(np.uint32)
        comp = np.where(keep, (comp << np.uint32(10)) | (negbit << np.uint32(9)) | mag, comp)
    return np.ascontiguousarray(comp.astype("<u4").reshape(-1, 1).view(np.uint8))


_FIELD = np.where(np.arange(1024) & 512, -1.0, 1.0) * (SQRT1_2 * (np.arange(1024) & ROTATION_MAG) / ROTATION_MAG)
"""Each 10-bit smallest-three field (sign bit, 9-bit magnitude) as its float64 component ``± m/511 · √½``."""


def decode_rotations(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest-three block (``N·4`` uint8) as unit quaternions ``[N, 4]`` (w, x, y, z) float32.

    Column by column in float64 (each x, y, z, w is the derived component where it is the largest, else one of
    the three stored ones), normalised with ``linalg.norm``'s summation order.

    Returns:
        ``(quats, overfull)``: ``overfull`` ``[N]`` marks rows whose three stored components have a
        squared norm above 1 (no writer makes them: they hold at most ¾); their largest component is
        taken as 0 and the quaternion normalised, as the reference and splat-transform do.
    """
    comp = np.asarray(block, np.uint8).reshape(-1, 4).copy().view("<u4").reshape(-1)
    largest = (comp >> np.uint32(30)).astype(np.uint8)
    # the three stored components, in x, y, z, w order without the largest; the first in the top bits
    stored = [_FIELD[(comp >> np.uint32(shift)) & np.uint32(0x3FF)] for shift in (20, 10, 0)]
    sum_sq = (stored[2] * stored[2] + stored[1] * stored[1]) + stored[0] * stored[0]  # the last stored first
    overfull = sum_sq > 1.0 + 1e-9
    derived = np.sqrt(np.maximum(0.0, 1.0 - sum_sq))
    xyzw = []
    for c in range(4):  # component c is stored[c] after the largest, stored[c - 1] before it
        before = stored[c] if c < 3 else derived
        after = stored[c - 1] if c > 0 else derived
        xyzw.append(np.where(largest == c, derived, np.where(largest > c, before, after)))
    x, y, z, w = xyzw
    norm = np.sqrt(((x * x + y * y) + z * z) + w * w)
    quats = np.empty((len(comp), 4), np.float32)
    for j, value in enumerate((w, x, y, z)):
        np.divide(value, norm, out=quats[:, j])
    return quats, overfull


def decode_rotations_v2(block: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The version-2 rotation block (``N·3`` uint8: x, y, z) as unit quaternions ``[N, 4]`` (w, x, y, z).

    Returns:
        ``(quats, overfull)``: ``overfull`` marks rows with ``x² + y² + z² > 1`` by more than the
        byte rounding allows (w is then 0 and the quaternion normalised).
    """
    xyz = np.asarray(block, np.uint8).reshape(-1, 3).astype(np.float64) / 127.5 - 1.0
    sum_sq = np.einsum("ij,ij->i", xyz, xyz)
    overfull = sum_sq > 1.0 + 3.0 * (1.0 / 127.5)  # three components each off by up to half a step
    q = np.concatenate([xyz, np.sqrt(np.maximum(0.0, 1.0 - sum_sq))[:, None]], axis=1)
    return _unit_wxyz(q), overfull


def _unit_wxyz(xyzw: np.ndarray) -> np.ndarray:
    """``[N, 4]`` x, y, z, w (float64, never all zero) as unit w, x, y, z float32."""
    norm = np.linalg.norm(xyzw, axis=1, keepdims=True)
    return (xyzw[:, _WXYZ] / norm).astype(np.float32)


# --------------------------------------------------------------------------------------- error bounds
ROTATION_ANGLE_BOUND = 0.005
"""Radians: the largest angle between a rotation and its smallest-three decoding. Each stored component is
off by at most ``e = ½ · √½ / 511`` (6.9e-4), so the three by ``√3·e``; the derived largest one (at least
½) by ``(2 · √¾ + √3·e) · √3·e``, about 2.1e-3; the quaternion by 2.4e-3, and the rotation by twice that."""


def error_bounds(fractional_bits: int = 12, sh1_bits: int = 5, sh_rest_bits: int = 4) -> dict[str, float]:
    """The largest decoding error of each attribute inside SPZ's ranges (``docs/formats/spz.md`` lists them).

    Returns:
        ``{"position": per-axis absolute, "log_scale": |Δ log σ|, "rotation": angle in radians,
        "opacity": |Δα|, "dc": |ΔDC|, "sh1": |Δ| of degree-1 coefficients, "sh_rest": |Δ| of degree 2-3}``.
    """
    return {
        "position": 2.0 ** -(fractional_bits + 1),
        "log_scale": 0.5 / SCALE_STEPS,
        "rotation": ROTATION_ANGLE_BOUND,
        "opacity": 0.5 / 255.0,
        "dc": 0.5 / (COLOR_SCALE * 255.0),
        "sh1": sh_error_bound(sh1_bits),
        "sh_rest": sh_error_bound(sh_rest_bits),
    }
