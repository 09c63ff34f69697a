"""The opt-in numba accelerator (``animus3d_io.accel``): its kernels give the numpy decoders' arrays, warnings
and errors on every file the format tests build, and choosing it is checked."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import animus3d_io
from animus3d_io import accel
from animus3d_io.errors import FormatError
from tests import test_ply_compressed as compressed_tests
from tests import test_spz as spz_tests
from tests.strategies import random_asset

numba = pytest.importorskip("numba")

FIELDS = ("means", "quats", "scales", "opacities", "sh")


def _read_both(path: Path) -> tuple[list[object], list[object]]:
    """``[splats or error, warning texts]`` of ``path`` read with numpy, then with numba."""
    out = []
    for name in ("numpy", "numba"):
        accel.set_accelerator(name)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                got: object = animus3d_io.load(path).splats
            except FormatError as exc:
                got = exc
        out.append([got, [str(w.message) for w in caught]])
    return out[0], out[1]


def _assert_same(path: Path) -> None:
    (a, warned_a), (b, warned_b) = _read_both(path)
    assert warned_a == warned_b
    if isinstance(a, Exception) or isinstance(b, Exception):
        assert type(a) is type(b) and str(a) == str(b)
        return
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype, name
        if name in ("scales", "quats"):  # libm's exp, and the order of a sum, may move the last bit
            np.testing.assert_array_max_ulp(x, y, maxulp=1)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.fixture(autouse=True)
def _back_to_numpy():
    yield
    accel.set_accelerator("numpy")


@pytest.mark.parametrize("sh_degree", [0, 1, 2, 3])
@pytest.mark.parametrize("suffix", [".compressed.ply", ".spz"])
def test_the_kernels_decode_our_files_as_numpy_does(sh_degree, suffix, tmp_path):
    path = tmp_path / f"a{suffix}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # lossy formats say what they clamp
        animus3d_io.save(random_asset(seed=sh_degree, n=700, sh_degree=sh_degree), path)
    _assert_same(path)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 600), st.sampled_from([0, 1, 2, 3, 4]))
def test_random_spz_bytes_decode_as_numpy_does(seed, n, degree):
    """Every byte random (overfull rotations and extreme positions included), degrees 0 to 4."""
    import tempfile

    blocks = spz_tests.raw_blocks(n, degree, seed=seed)
    rng = np.random.default_rng(seed)
    blocks[4] = rng.integers(0, 256, 4 * n, dtype=np.uint8).tobytes()  # random smallest-three words
    with tempfile.TemporaryDirectory() as folder:
        _assert_same(spz_tests.write(Path(folder), spz_tests.ngsp_file(n, degree, blocks=blocks)))


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 700), st.sampled_from([0, 1, 3]), st.booleans())
def test_random_compressed_ply_words_decode_as_numpy_does(seed, n, sh_degree, colour_bounds):
    """Random packed words (overfull rotations included) and SH bytes under our writer's header and bounds."""
    import tempfile

    from animus3d_io.formats import ply_packed

    rng = np.random.default_rng(seed)
    source = random_asset(seed=seed % 1000, n=n, sh_degree=sh_degree).splats
    packed = ply_packed.encode(source)
    words = rng.integers(0, 2**32, packed.words.shape, dtype=np.uint64).astype(np.uint32)
    sh = rng.integers(0, 256, packed.sh.shape, dtype=np.uint8)
    chunk_names = ply_packed.POSITION_BOUNDS + ply_packed.SCALE_BOUNDS
    chunk_names += ply_packed.COLOR_BOUNDS if colour_bounds else ()
    head = ["ply", "format binary_little_endian 1.0", f"element chunk {packed.chunks.shape[0]}"]
    head += [f"property float {p}" for p in chunk_names]
    head += [f"element vertex {n}"] + [f"property uint {p}" for p in ply_packed.PACKED]
    if sh.shape[1]:
        head += [f"element sh {n}"] + [f"property uchar f_rest_{i}" for i in range(sh.shape[1])]
    body = packed.chunks[:, : len(chunk_names)].tobytes() + words.tobytes() + sh.tobytes()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "r.ply"
        path.write_bytes(("\n".join(head + ["end_header"]) + "\n").encode() + body)
        _assert_same(path)


@pytest.mark.parametrize(
    ("build", "message"), [c[1:] for c in compressed_tests.MALFORMED], ids=[c[0] for c in compressed_tests.MALFORMED]
)
def test_malformed_compressed_plys_fail_the_same_way(build, message, tmp_path):
    path = tmp_path / "bad.compressed.ply"
    path.write_bytes(build())
    _assert_same(path)


@pytest.mark.parametrize(
    ("case", "data", "message"),
    spz_tests.MALFORMED + spz_tests.WARNED,
    ids=[m[0] for m in spz_tests.MALFORMED + spz_tests.WARNED],
)
def test_malformed_and_odd_spz_files_fail_or_warn_the_same_way(case, data, message, tmp_path):
    _assert_same(spz_tests.write(tmp_path, data))


def test_the_big_endian_compressed_ply_reads_the_same(tmp_path):
    compressed_tests.test_big_endian_files_read_the_same(tmp_path)  # built by the format test, then:
    _assert_same(tmp_path / "be.compressed.ply")


def test_an_overfull_spz_rotation_is_named_as_numpy_names_it(tmp_path):
    word = struct.pack("<I", 511 | 511 << 10 | 511 << 20)
    blocks = spz_tests.raw_blocks(3, 1)
    blocks[4] = word * 3
    (_, warned), (_, warned_numba) = _read_both(spz_tests.write(tmp_path, spz_tests.ngsp_file(3, 1, blocks=blocks)))
    assert any("rotations: 3 splat(s) (first: splat 0)" in w for w in warned_numba) and warned == warned_numba
