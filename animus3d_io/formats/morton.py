"""Morton (Z-order) sorting of splat positions, for the writers whose files gain from spatial order.

A PlayCanvas compressed PLY quantises each run of 256 splats against that run's bounds, so
splats that are near each other in the file must be near each other in space; a SOG's WebP
images compress better for the same reason. Both writers (``order="morton"``) sort by the
Morton code of the positions quantised over their bounding box, ties in input order.

The sort packs each splat's index into the low bits of its 64-bit key, so one plain sort of the keys
gives the order, ties broken by index (a stable order), about ten times as fast as a stable argsort of
the codes: the code then keeps ``⌊(64 − index bits) / 3⌋`` bits per axis (at most 21): 14 for up to 2²¹
splats, 13 up to 2²⁴. That is 8,192 cells or more along the longest axis, far finer than the 256-splat
runs that the order is for.
"""

from __future__ import annotations

import numpy as np

BITS = 21
"""The most bits per axis of the quantised position (3 × 21 = 63 bits per code)."""

_CHUNK_BITS = 11
"""Bits of one axis spread per table lookup (two lookups cover 21 bits)."""


def _spread_table() -> np.ndarray:
    """``[2048]`` uint64: each 11-bit value with bit i moved to bit 3i."""
    v = np.arange(1 << _CHUNK_BITS, dtype=np.uint64)
    out = np.zeros_like(v)
    for i in range(_CHUNK_BITS):
        out |= ((v >> np.uint64(i)) & np.uint64(1)) << np.uint64(3 * i)
    return out


_SPREAD = _spread_table()


def _spread(v: np.ndarray) -> np.ndarray:
    """The 21 low bits of each value moved to every third bit of a uint64 (bit i → bit 3i)."""
    x = np.asarray(v).astype(np.intp) & ((1 << BITS) - 1)
    low = _SPREAD[x & ((1 << _CHUNK_BITS) - 1)]
    low |= _SPREAD[x >> _CHUNK_BITS] << np.uint64(3 * _CHUNK_BITS)
    return low


def bits_per_axis(count: int) -> int:
    """Bits per axis of the code that :func:`morton_order` sorts ``count`` splats by (index bits left free)."""
    index_bits = max(1, (max(count, 1) - 1).bit_length())
    return min(BITS, (64 - index_bits) // 3)


def morton_codes(points: np.ndarray, bits: int = BITS) -> np.ndarray:
    """``[N]`` uint64 Morton codes of ``points`` ``[N, 3]`` (finite) quantised to ``bits`` (1..21) bits per axis
    over their bounding box; x in the lowest bit of each triple.

    An axis of zero extent contributes zeros.
    """
    if not 1 <= bits <= BITS:
        raise ValueError(f"bits per axis must be 1..{BITS}, got {bits}")
    points = np.asarray(points)
    code = np.zeros(points.shape[0], np.uint64)
    if points.shape[0] == 0:
        return code
    steps = (1 << bits) - 1
    for axis in range(3):
        q = points[:, axis].astype(np.float64)  # one column at a time: min(axis=0) of [N, 3] is slow
        lo, extent = q.min(), q.max() - q.min()
        if not extent > 0:
            continue
        q -= lo
        q *= steps / extent
        np.floor(q, out=q)
        np.clip(q, 0, steps, out=q)
        code |= _spread(q) << np.uint64(axis)
    return code


def morton_order(points: np.ndarray) -> np.ndarray:
    """``[N]`` int64 permutation that sorts ``points`` ``[N, 3]`` along the Morton curve, ties in input order.

    The code has :func:`bits_per_axis` ``(N)`` bits per axis; its key is ``code << index bits | index``.
    """
    n = np.asarray(points).shape[0]
    index_bits = max(1, (max(n, 1) - 1).bit_length())
    keys = morton_codes(points, bits_per_axis(n)) << np.uint64(index_bits)
    keys |= np.arange(n, dtype=np.uint64)
    keys.sort()
    keys &= np.uint64((1 << index_bits) - 1)
    return keys.astype(np.int64)
