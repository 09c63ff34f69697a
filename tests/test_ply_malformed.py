"""Malformed PLY files and PLY sequences: each case must fail with a located message (file,
element/property, row, value) and never allocate what a corrupt header claims."""

from __future__ import annotations

import json
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io.errors import FormatError
from animus3d_io.formats import ply, ply_sequence
from tests.strategies import random_asset, random_splats

CORE = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
        "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
TYPES = {"f4": "float", "f8": "double", "u1": "uchar", "i4": "int"}


def columns(n: int = 10, names: list[str] = CORE, dtypes: dict[str, str] | None = None) -> dict[str, np.ndarray]:
    """Valid raw columns (rot_0 = 1, everything else small) in the given order and dtypes."""
    rng = np.random.default_rng(1)
    out = {}
    for name in names:
        col = rng.normal(size=n) * 0.1
        if name == "rot_0":
            col = col + 1.0
        out[name] = col.astype((dtypes or {}).get(name, "f4"))
    return out


def ply_bytes(cols: dict[str, np.ndarray], fmt: str = "binary_little_endian", count: int | None = None,
              extra_header: str = "", newline: str = "\n") -> bytes:
    """A PLY written by hand (not by any library), so the header can say anything."""
    n = len(next(iter(cols.values())))
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt, "<")
    head = ["ply", f"format {fmt} 1.0", f"element vertex {n if count is None else count}"]
    head += [f"property {TYPES[v.dtype.str[1:]]} {k}" for k, v in cols.items()] + [extra_header, "end_header"]
    text = newline.join(line for line in head if line) + newline
    if fmt == "ascii":
        rows = zip(*[c.tolist() for c in cols.values()])
        return (text + "".join(" ".join(repr(v) for v in r) + "\n" for r in rows)).encode()
    arr = np.empty(n, [(k, order + v.dtype.str[1:]) for k, v in cols.items()])
    for k, v in cols.items():
        arr[k] = v
    return text.encode() + arr.tobytes()


def with_value(name: str, row: int, value: float, **kw) -> Callable[[], bytes]:
    def build() -> bytes:
        cols = columns(**kw)
        cols[name][row] = value
        return ply_bytes(cols)
    return build


def zero_quat() -> bytes:
    cols = columns()
    for i in range(4):
        cols[f"rot_{i}"][4] = 0.0
    return ply_bytes(cols)


def truncated(cut: int) -> Callable[[], bytes]:
    return lambda: ply_bytes(columns())[:-cut]


def _rest(count: int) -> list[str]:
    return CORE + [f"f_rest_{j}" for j in range(count)]


PLY_CASES = [
    # id, file bytes, expected message (re.search); every row/value here is asserted
    ("truncated body", truncated(30),
     r"t\.ply: element 'vertex': row 9: property 'opacity': truncated: .*declares 10 rows of 56 bytes"),
    ("count exceeds rows", lambda: ply_bytes(columns(), count=11),
     r"t\.ply: element 'vertex': row 10: property 'x': truncated: .*declares 11 rows"),
    ("count 10**12", lambda: ply_bytes(columns(), count=10**12),
     r"t\.ply: element 'vertex': row 10: property 'x': truncated: .*declares 1000000000000 rows of 56 bytes"),
    ("NaN", with_value("y", 3, np.nan), r"t\.ply: element 'vertex': row 3: property 'y': value nan: not finite"),
    ("Inf", with_value("scale_1", 2, np.inf),
     r"t\.ply: element 'vertex': row 2: property 'scale_1': value inf: not finite"),
    ("-Inf in f_rest", with_value("f_rest_7", 5, -np.inf, names=_rest(9)),
     r"t\.ply: element 'vertex': row 5: property 'f_rest_7': value -inf: not finite"),
    ("sigma overflows", with_value("scale_0", 6, 100.0),
     r"t\.ply: element 'vertex': row 6: property 'scale_0': value 100\.0: σ = exp\(raw\) overflows float32"),
    ("non-float x", lambda: ply_bytes(columns(dtypes={"x": "u1"})),
     r"t\.ply: element 'vertex': property 'x': value 'uchar': type 'uchar': a core 3DGS property must be float"),
    ("int opacity", lambda: ply_bytes(columns(dtypes={"opacity": "i4"})),
     r"t\.ply: element 'vertex': property 'opacity': value 'int': type 'int'"),
    ("missing required", lambda: ply_bytes(columns(names=[c for c in CORE if c not in ("opacity", "rot_3")])),
     r"t\.ply: element 'vertex': missing required properties: opacity, rot_3"),
    ("empty file", lambda: b"", r"t\.ply: the file is empty \(0 bytes\)"),
    ("impossible f_rest count", lambda: ply_bytes(columns(names=_rest(12))),
     r"t\.ply: element 'vertex': property 'f_rest_\*': value 12: 12 f_rest properties: the count must be "
     r"3·\(\(d\+1\)²−1\)"),
    ("f_rest numbering gap", lambda: ply_bytes(columns(names=_rest(8) + ["f_rest_10"])),
     r"t\.ply: element 'vertex': property 'f_rest_8': value 9: f_rest properties are not numbered 0\.\.8"),
    ("zero quaternion", zero_quat,
     r"t\.ply: element 'vertex': row 4: property 'rot_0\.\.rot_3': value \[0\.0, 0\.0, 0\.0, 0\.0\]: zero quaternion"),
    ("not a PLY", lambda: b"solid cube\nfacet normal 0 0 1\n",
     r"t\.ply: not a PLY file: the first line is 'solid cube'"),
    ("header never ends", lambda: b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n",
     r"t\.ply: the header never ends"),
    ("unknown type", lambda: ply_bytes(columns()).replace(b"property float z", b"property half z"),
     r"t\.ply: value 'property half z': header line 6: unknown PLY type 'half'"),
    ("bad count", lambda: ply_bytes(columns()).replace(b"element vertex 10", b"element vertex -1"),
     r"t\.ply: value 'element vertex -1': header line 3: expected 'element <name> <count>'"),
    ("list property", lambda: ply_bytes(columns(), extra_header="property list uchar int idx"),
     r"t\.ply: element 'vertex': property 'idx': value 'list uchar int': list properties cannot describe a splat"),
    ("no vertex element", lambda: ply_bytes(columns()).replace(b"element vertex", b"element point"),
     r"t\.ply: no element 'vertex' \(elements: 'point'\)"),
    ("ASCII truncated", lambda: ply_bytes(columns(n=30), fmt="ascii", count=40),
     r"t\.ply: element 'vertex': row 30: early end-of-file"),
    ("ASCII count 10**12", lambda: ply_bytes(columns(), fmt="ascii", count=10**12),
     r"t\.ply: element 'vertex': value 1000000000000: the header declares 1000000000000 rows but the \d+ bytes"),
    ("ASCII bad token", lambda: bad_ascii_token(),
     r"t\.ply: element 'vertex': row 0: property 'x': malformed input"),
    ("ASCII NaN", lambda: ply_bytes(with_cols_ascii_nan(), fmt="ascii"),
     r"t\.ply: element 'vertex': row 1: property 'z': value nan: not finite"),
]


def bad_ascii_token() -> bytes:
    head, body = ply_bytes(columns(), fmt="ascii").split(b"end_header\n")
    return head + b"end_header\n" + b"abc" + body[body.index(b" "):]


def with_cols_ascii_nan() -> dict[str, np.ndarray]:
    cols = columns()
    cols["z"][1] = np.nan
    return cols


@pytest.mark.parametrize(("build", "message"), [c[1:] for c in PLY_CASES], ids=[c[0] for c in PLY_CASES])
def test_malformed_ply_is_a_located_error(build: Callable[[], bytes], message: str, tmp_path: Path) -> None:
    path = tmp_path / "t.ply"
    path.write_bytes(build())
    with pytest.raises(FormatError, match=message):
        animus3d_io.load(path, format="ply")
    problems = ply.validate_file(path)  # the same finding, listed rather than raised
    assert [p for p in problems if p.severity == "error"], problems


@pytest.mark.parametrize("fmt", ["binary_little_endian", "ascii"])
def test_huge_count_is_refused_before_allocating(fmt: str, tmp_path: Path) -> None:
    path = tmp_path / "huge.ply"
    path.write_bytes(ply_bytes(columns(), fmt=fmt, count=10**12))
    tracemalloc.start()
    try:
        with pytest.raises(FormatError, match="1000000000000 rows"):
            ply.read(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 4 * 2**20  # a header's worth, not 56 TB


def test_validate_file_lists_every_problem_with_counts(tmp_path: Path) -> None:
    cols = columns(n=20)
    cols["x"][[2, 5, 7]] = np.nan
    cols["opacity"][9] = np.inf
    for i in range(4):
        cols[f"rot_{i}"][[11, 12]] = 0.0
    path = tmp_path / "many.ply"
    path.write_bytes(ply_bytes(cols))
    found = {(p.attribute, p.index, p.count) for p in ply.validate_file(path)}
    assert found == {("vertex.x", 2, 3), ("vertex.opacity", 9, 1), ("vertex.rot_0..rot_3", 11, 2)}
    bad = tmp_path / "types.ply"
    bad.write_bytes(ply_bytes(columns(names=[c for c in CORE if c != "rot_2"], dtypes={"x": "u1", "y": "i4"})))
    found = {(p.attribute, p.value) for p in ply.validate_file(bad)}
    assert found == {("vertex", None), ("vertex.x", "uchar"), ("vertex.y", "int")}


VARIANTS = {"binary_big_endian": {"fmt": "binary_big_endian"}, "ascii": {"fmt": "ascii"},
            "crlf header": {"newline": "\r\n"}, "ascii crlf": {"fmt": "ascii", "newline": "\r\n"},
            "trailing comment lines": {"extra_header": "comment made by hand"}}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_well_formed_variants_read_the_same_values(variant: str, tmp_path: Path) -> None:
    cols = columns(n=7, names=_rest(24))
    ref = tmp_path / "ref.ply"
    ref.write_bytes(ply_bytes(cols))
    other = tmp_path / "other.ply"
    other.write_bytes(ply_bytes(cols, **VARIANTS[variant]))
    a, b = ply.read_splats(ref)[0], ply.read_splats(other)[0]
    assert b.sh_degree == 2 and a.allclose(b, rtol=0, atol=0)


# ------------------------------------------------------------------------------ sequences
def _sequence(tmp_path: Path, frames: int = 3) -> Path:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(n=4, frames=frames, sh_degree=0), folder)
    return folder


def _edit_manifest(folder: Path, change: Callable[[dict], None]) -> None:
    path = folder / "sequence.json"
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))


def seq_missing_frame(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    (folder / "frame_0001.ply").unlink()
    return folder


def seq_extra_frame(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    (folder / "frame_0009.ply").write_bytes((folder / "frame_0000.ply").read_bytes())
    return folder


def seq_schema(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    _edit_manifest(folder, lambda d: d.update(fps="fast"))
    return folder


def seq_bad_file_name(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    _edit_manifest(folder, lambda d: d["frames"][2].update(file="../frame_0002.ply"))
    return folder


def seq_times(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    _edit_manifest(folder, lambda d: d["frames"][2].update(time=0.0))
    return folder


def seq_count(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    ply.write_splats(random_splats(np.random.default_rng(3), 3, 0), folder / "frame_0001.ply")
    return folder


def seq_bad_json(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    (folder / "sequence.json").write_text('{"format": "animus3d-ply-sequence",\n "fps": 24,,}')
    return folder


def seq_no_manifest(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    (folder / "sequence.json").unlink()
    return folder


def seq_nan_frame(tmp_path: Path) -> Path:
    folder = _sequence(tmp_path)
    cols = columns(n=4)
    cols["x"][2] = np.nan
    (folder / "frame_0002.ply").write_bytes(ply_bytes(cols))
    return folder


SEQUENCE_CASES = [
    ("missing frame", seq_missing_frame,
     r"seq/sequence\.json: value 'frame_0001\.ply': at JSON pointer '/frames/1/file': frame 1 is missing"),
    ("extra frame", seq_extra_frame,
     r"seq/sequence\.json: value 'frame_0009\.ply': 1 frame file\(s\) in the folder are not listed in 'frames'"),
    ("manifest fails schema", seq_schema,
     r"seq/sequence\.json: at JSON pointer '/fps': 'fast' is not of type 'number', 'null'"),
    ("file name leaves folder", seq_bad_file_name,
     r"seq/sequence\.json: at JSON pointer '/frames/2/file': '\.\./frame_0002\.ply' does not match"),
    ("times not increasing", seq_times,
     r"seq/sequence\.json: value 0\.0: at JSON pointer '/frames/2/time': frame times must be strictly increasing"),
    ("frame with a different count", seq_count,
     r"seq/frame_0001\.ply: element 'vertex': value 3: frame 1 has 3 splats but the canonical canonical\.ply has 4"),
    ("invalid JSON", seq_bad_json, r"seq/sequence\.json: not valid JSON: .*\(line 2, column 12\)"),
    ("no manifest", seq_no_manifest, r"seq: no sequence\.json in this folder \(4 \.ply files found\)"),
    ("NaN inside a frame", seq_nan_frame,
     r"seq/frame_0002\.ply: element 'vertex': row 2: property 'x': value nan: not finite"),
]


@pytest.mark.parametrize(("build", "message"), [c[1:] for c in SEQUENCE_CASES], ids=[c[0] for c in SEQUENCE_CASES])
def test_malformed_sequence_is_a_located_error(build: Callable[[Path], Path], message: str, tmp_path: Path) -> None:
    folder = build(tmp_path)
    with pytest.raises(FormatError, match=message):
        animus3d_io.load(folder)


def test_manifest_is_checked_before_writing(tmp_path: Path) -> None:
    asset = random_asset(n=3, frames=2)
    asset = asset.replace(metadata=asset.metadata.replace(provenance={"tool": object()}))
    with pytest.raises(FormatError, match=r"seq/sequence\.json: the manifest cannot be written as JSON"):
        animus3d_io.save(asset, tmp_path / "seq")
    with pytest.raises(FormatError, match=r"sequence\.json: at JSON pointer '/fps': -1 is less than or equal to the "
                                          r"minimum of 0"):
        ply_sequence.check_manifest({"format": "animus3d-ply-sequence", "version": 1, "fps": -1, "frames": []},
                                    tmp_path / "sequence.json")
    bad = random_asset(n=3, frames=2)
    bad = bad.replace(metadata=bad.metadata.replace(color_space="rec2020"))
    with pytest.raises(FormatError, match=r"seq/sequence\.json: at JSON pointer '/color_space': 'rec2020' is not"):
        animus3d_io.save(bad, tmp_path / "seq", validate=False)
    assert not (tmp_path / "seq").exists()
