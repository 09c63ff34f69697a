"""The Morton order of the compressed-PLY and SOG writers: codes against a bit-by-bit reference, and the
order against a stable argsort of the codes (ties keep the input order)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from animus3d_io.formats import morton


def _interleave(x: int, y: int, z: int, bits: int) -> int:
    """The reference: bit i of x, y, z to bits 3i, 3i + 1, 3i + 2."""
    code = 0
    for i in range(bits):
        code |= ((x >> i) & 1) << (3 * i) | ((y >> i) & 1) << (3 * i + 1) | ((z >> i) & 1) << (3 * i + 2)
    return code


@given(st.lists(st.integers(0, (1 << morton.BITS) - 1), min_size=1, max_size=50))
def test_spread_moves_bit_i_to_bit_3i(values):
    got = morton._spread(np.array(values, np.int64))
    assert [int(v) for v in got] == [_interleave(v, 0, 0, morton.BITS) for v in values]


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(1, 300), st.sampled_from([1, 5, 13, 14, 21]))
def test_codes_interleave_the_quantised_positions(seed, n, bits):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)) * rng.uniform(0.01, 100.0, size=3)
    got = morton.morton_codes(points, bits)
    steps = (1 << bits) - 1
    lo, hi = points.min(axis=0), points.max(axis=0)
    for row, code in zip(points, got):
        q = [
            int(np.clip(np.floor((row[a] - lo[a]) * (steps / (hi[a] - lo[a]))), 0, steps)) if hi[a] > lo[a] else 0
            for a in range(3)
        ]
        assert int(code) == _interleave(*q, bits)


@settings(max_examples=40)
@given(st.integers(0, 2**32 - 1), st.integers(0, 2000), st.booleans())
def test_the_order_is_a_stable_sort_of_the_codes(seed, n, duplicates):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3)).astype(np.float32)
    if duplicates and n > 4:  # repeated splats: ties must keep the input order
        points[rng.integers(0, n, n // 2)] = points[0]
    order = morton.morton_order(points)
    assert order.dtype == np.int64 and sorted(order.tolist()) == list(range(n))
    expected = np.argsort(morton.morton_codes(points, morton.bits_per_axis(n)), kind="stable")
    assert np.array_equal(order, expected)


def test_a_flat_axis_contributes_zeros_and_an_empty_input_gives_nothing():
    points = np.c_[np.arange(8.0), np.zeros(8), np.full(8, 2.5)]
    codes = morton.morton_codes(points, 3)
    assert [int(c) for c in codes] == [_interleave(x, 0, 0, 3) for x in range(8)]
    assert morton.morton_order(np.zeros((0, 3))).shape == (0,)


@pytest.mark.parametrize(
    "count, bits",
    [
        (1, 21),
        (2, 21),
        (1 << 10, 18),
        (1 << 16, 16),
        (1 << 21, 14),
        ((1 << 21) + 1, 14),
        ((1 << 22) + 1, 13),
        (1 << 24, 13),
    ],
)
def test_bits_per_axis_leave_room_for_the_index(count, bits):
    assert morton.bits_per_axis(count) == bits
    assert 3 * bits + max(1, (count - 1).bit_length()) <= 64


@pytest.mark.parametrize("bits", [0, 22])
def test_bits_outside_1_to_21_are_refused(bits):
    with pytest.raises(ValueError, match="bits per axis must be 1..21"):
        morton.morton_codes(np.zeros((2, 3)), bits)
