"""Byte-level mutations, blind to the format: bit flips, interesting values, truncation, chunks, splices.

Every mutator is ``(rng, data, donor) -> (new data, note)``: ``rng`` is a :class:`random.Random` (so a
seed replays the same input), ``donor`` another file of the same role to splice from (or None), and
the note says what was done, for the findings' record. Positions favour the first 512 bytes, where
headers, counts and offsets live.
"""

from __future__ import annotations

import random
import struct
from collections.abc import Callable

Mutator = Callable[[random.Random, bytes, "bytes | None"], "tuple[bytes, str]"]

INTERESTING_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0x20, 0x0A, 0x0D, 0x22, 0x2C, 0x5B, 0x7B, 0xE9)
"""Single bytes worth trying: zero, the sign and top bits, whitespace, JSON punctuation, a Latin-1 byte."""

INTERESTING_INTS = (0, 1, -1, 2, 3, 4, 16, 64, 127, 128, 255, 256, 4096, 32767, 32768, 65535, 65536,
                    2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**40, 2**53, 2**62, 2**63 - 1, -(2**31), -(2**63),
                    10**9, 10**12)  # fmt: skip
"""Integers worth writing over a count, an offset or a length (truncated to the width written)."""

INTERESTING_TEXT = (b"0", b"-1", b"1", b"2", b"255", b"256", b"65536", b"2147483647", b"2147483648",
                    b"4294967296", b"9223372036854775808", b"1000000000000", b"-2147483649", b"1e400", b"-1e400",
                    b"1e-400", b"nan", b"NaN", b"-nan", b"inf", b"-inf", b"Infinity", b"-Infinity", b"1" + b"0" * 400,
                    b"0x10", b"1e38", b"3.4e39", b"-0", b"0.5", b"\xc3\xa9", b"\xff", b"", b" ", b"null", b"true",
                    b'""', b"[]", b"{}", b"[[[[[[[[[[", b"]]]]", b"\x00", b"\n")  # fmt: skip
"""Tokens worth writing over a number or a word in a text format: big ints, overflows, NaN spellings, junk."""


def position(rng: random.Random, size: int) -> int:
    """An offset in ``[0, size)``: half the time in the first 512 bytes (headers), else anywhere."""
    if size <= 0:
        return 0
    if rng.random() < 0.5:
        return rng.randrange(min(size, 512))
    return rng.randrange(size)


def bit_flip(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Flip 1 to 4 bits, each at its own position."""
    out = bytearray(data)
    if not out:
        return data, "bit flip: nothing to flip"
    flips = []
    for _ in range(rng.choice((1, 1, 1, 2, 4))):
        at = position(rng, len(out))
        bit = rng.randrange(8)
        out[at] ^= 1 << bit
        flips.append(f"{at}.{bit}")
    return bytes(out), f"bit flip at {', '.join(flips)}"


def set_byte(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Overwrite one byte with an interesting value (or a random one)."""
    if not data:
        return data, "set byte: empty"
    at = position(rng, len(data))
    value = rng.choice(INTERESTING_BYTES) if rng.random() < 0.8 else rng.randrange(256)
    return data[:at] + bytes([value]) + data[at + 1 :], f"byte {at} := 0x{value:02x}"


def set_int(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Overwrite 2, 4 or 8 bytes with an interesting integer, either endian, often at an aligned offset."""
    width = rng.choice((2, 4, 8))
    if len(data) < width:
        return data, "set int: too short"
    at = position(rng, len(data) - width + 1)
    if rng.random() < 0.6:
        at -= at % width
    value = rng.choice(INTERESTING_INTS)
    if rng.random() < 0.2:  # near the value already there: off by one, doubled
        value = int.from_bytes(data[at : at + width], "little") + rng.choice((-1, 1, 2**8, 2**16))
    order = "<" if rng.random() < 0.75 else ">"
    code = {2: "H", 4: "I", 8: "Q"}[width]
    packed = struct.pack(order + code, value % (1 << (8 * width)))
    return data[:at] + packed + data[at + width :], f"int{8 * width}{order} at {at} := {value}"


def set_float(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Overwrite a 4-byte aligned float32 with NaN, ±Inf, a huge, tiny or negative value."""
    if len(data) < 4:
        return data, "set float: too short"
    at = rng.randrange(len(data) - 3)
    at -= at % 4
    value = rng.choice((float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38, 1e-45, -1.0, 0.0, -0.0, 2.0))
    return data[:at] + struct.pack("<f", value) + data[at + 4 :], f"float32 at {at} := {value!r}"


def truncate(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Cut the file short: anywhere, in the header, or by a few bytes."""
    if not data:
        return data, "truncate: empty"
    choice = rng.random()
    if choice < 0.3:
        size = len(data) - rng.randint(1, min(16, len(data)))
    else:
        size = position(rng, len(data))
    return data[:size], f"truncate to {size} of {len(data)} bytes"


def _chunk(rng: random.Random, size: int) -> tuple[int, int]:
    """``(start, length)`` of a chunk: short ones are likelier."""
    if size == 0:
        return 0, 0
    start = position(rng, size)
    length = min(size - start, rng.choice((1, 2, 4, 8, 16, 64, 256, 4096)))
    return start, max(length, 1)


def delete_chunk(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Remove a chunk, shifting everything after it."""
    start, length = _chunk(rng, len(data))
    return data[:start] + data[start + length :], f"delete {length} bytes at {start}"


def duplicate_chunk(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Insert a copy of a chunk somewhere else (or right after itself)."""
    start, length = _chunk(rng, len(data))
    piece = data[start : start + length]
    at = start + length if rng.random() < 0.5 else position(rng, len(data) + 1)
    return data[:at] + piece + data[at:], f"duplicate {length} bytes from {start} at {at}"


def overwrite_chunk(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Copy a chunk over another place of the same length (the size stays)."""
    start, length = _chunk(rng, len(data))
    if length == 0:
        return data, "overwrite: empty"
    at = rng.randrange(max(1, len(data) - length + 1))
    return data[:at] + data[start : start + length] + data[at + length :], f"copy {length} bytes from {start} over {at}"


def insert_bytes(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """Insert a few random or interesting bytes."""
    at = position(rng, len(data) + 1)
    if rng.random() < 0.5:
        piece = bytes(rng.randrange(256) for _ in range(rng.choice((1, 2, 4, 8, 32))))
    else:
        piece = rng.choice(INTERESTING_TEXT)
    return data[:at] + piece + data[at:], f"insert {piece[:16]!r} at {at}"


def splice(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """This file's head on the donor's tail (a file of the same role from another seed)."""
    if not donor:
        return truncate(rng, data)
    cut = position(rng, len(data) + 1)
    other = rng.randrange(len(donor) + 1) if rng.random() < 0.5 else min(cut, len(donor))
    return data[:cut] + donor[other:], f"splice head {cut} with donor tail from {other}"


def replace_token(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """In text, overwrite a run of digits or letters with an interesting token (works on any format)."""
    if not data:
        return data, "token: empty"
    at = position(rng, len(data))
    word = bytes(range(48, 58)) + b".-+eE" + bytes(range(65, 91)) + bytes(range(97, 123)) + b"_"
    start = at
    while start > 0 and data[start - 1] in word:
        start -= 1
    end = at
    while end < len(data) and data[end] in word:
        end += 1
    token = rng.choice(INTERESTING_TEXT)
    return data[:start] + token + data[end:], f"token {data[start:end][:24]!r} at {start} := {token[:24]!r}"


GENERIC: tuple[tuple[Mutator, float], ...] = (
    (bit_flip, 3.0), (set_byte, 2.0), (set_int, 3.0), (set_float, 1.0), (truncate, 1.0), (delete_chunk, 1.0),
    (duplicate_chunk, 1.0), (overwrite_chunk, 1.0), (insert_bytes, 1.0), (splice, 0.7), (replace_token, 1.0),
)  # fmt: skip
"""Every blind mutator with its relative weight."""


def pick(rng: random.Random, table: tuple[tuple[Mutator, float], ...]) -> Mutator:
    """One mutator of ``table``, chosen by weight."""
    funcs = [f for f, _ in table]
    return rng.choices(funcs, weights=[w for _, w in table])[0]


def generic(rng: random.Random, data: bytes, donor: bytes | None = None) -> tuple[bytes, str]:
    """One blind mutation of ``data``."""
    return pick(rng, GENERIC)(rng, data, donor)
