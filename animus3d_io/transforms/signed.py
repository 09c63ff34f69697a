"""Signed permutations: the exact float32 kernel behind every axis-aligned frame change.

A frame change between two letter codes (``RDF`` → ``RUB`` …) maps each axis to ± another axis,
so positions, quaternion components and — for the common cases — SH coefficients are only
permuted and negated. :class:`SignedPermutation` applies ``out[..., i] = signs[i] · v[..., perm[i]]``
to the last axis of a C-contiguous array as at most two flat, contiguous numpy passes (a gather
with 4-byte items, then one multiply by a precomputed sign tile), instead of one strided
operation per column, whose inner loops are only a few elements long.

The multiply by ±1 is an IEEE float32 multiply, so every path here (whole array, chunk by chunk,
into a caller's buffer) gives the same bits as ``np.multiply(v[..., perm], signs)``.
"""

from __future__ import annotations

import numpy as np

_TILE_ROWS = 64
"""Rows of the sign tile: the multiply runs over ``[rows / 64, 64 · width]`` (long inner loops)."""


def signed_permutation(matrix: np.ndarray, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray] | None:
    """``(perm, signs)`` with ``matrix[i, perm[i]] = signs[i] = ±1`` and zeros elsewhere, else None."""
    r = np.rint(matrix)
    if np.max(np.abs(matrix - r)) > tol or not np.all(np.sum(np.abs(r), axis=1) == 1):
        return None
    if not np.all(np.sum(np.abs(r), axis=0) == 1):
        return None
    perm = np.argmax(np.abs(r), axis=1)
    return perm, r[np.arange(r.shape[0]), perm]


class SignedPermutation:
    """``out[n, i] = signs[i] · values[n, perm[i]]`` over rows of ``width`` float32 values.

    Args:
        perm: ``[C]`` source column of each output column.
        signs: ``[C]`` ±1.
        group: consecutive values moved together per column (3 for SH, whose rows are
            ``[K, 3]`` and whose coefficients move as RGB triples); the row width is ``C · group``.
    """

    def __init__(self, perm: np.ndarray, signs: np.ndarray, group: int = 1) -> None:
        perm = np.asarray(perm, dtype=np.intp)
        signs = np.asarray(signs, dtype=np.float32)
        self.width = perm.size * group
        # flat column index of every output value (perm applied to whole groups)
        flat = (perm[:, None] * group + np.arange(group)[None, :]).reshape(-1)
        self._gather = None if np.array_equal(flat, np.arange(self.width)) else flat
        row_signs = np.repeat(signs, group)
        self._row_signs = row_signs
        self._tile = np.tile(row_signs, _TILE_ROWS)

    @property
    def is_identity(self) -> bool:
        """True when nothing moves and every sign is +1 (the multiply still runs, see module doc)."""
        return self._gather is None and bool(np.all(self._row_signs == 1))

    def __call__(self, values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Apply to ``values`` (any shape whose trailing axes hold ``width`` values per row).

        Args:
            values: float32-convertible array; its size must be a multiple of ``width``.
            out: optional C-contiguous float32 array of the same shape, filled and returned.

        Returns:
            float32 array of ``values``' shape.
        """
        v = np.ascontiguousarray(values, dtype=np.float32)
        if out is None:
            out = np.empty(v.shape, np.float32)
        rows = v.size // self.width
        src = v.reshape(rows, self.width)
        dst = out.reshape(rows, self.width)
        if self._gather is not None:
            np.take(src, self._gather, axis=1, out=dst, mode="wrap")  # valid indices; "raise" would buffer
            src = dst
        self._multiply(src, dst, rows)
        return out

    def _multiply(self, src: np.ndarray, dst: np.ndarray, rows: int) -> None:
        whole = rows - rows % _TILE_ROWS
        if whole:
            shape = (whole // _TILE_ROWS, _TILE_ROWS * self.width)
            np.multiply(src[:whole].reshape(shape), self._tile, out=dst[:whole].reshape(shape))
        if whole < rows:
            np.multiply(src[whole:], self._row_signs, out=dst[whole:])
