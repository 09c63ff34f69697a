"""PLY files other tools write (issue 10): ±inf opacity logits are read as opacity 1 and 0 with one
warning per file, in single PLYs and in PLY sequences, and our writer never writes them back.

The malformed side (NaN opacity, infinite positions/scales/rotations, PlayCanvas compressed PLY,
SOG meta.json) is in the tables of ``tests/test_ply_malformed.py``.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData, PlyElement

import animus3d_io
from animus3d_io.activations import sigmoid
from animus3d_io.formats import ply, ply_sequence
from tests.strategies import random_asset

NAMES = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity",
         "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip
OPACITY = np.array([0.3, np.inf, -np.inf, np.inf, -2.0, np.inf, -np.inf, 1.5], np.float64)
WARNING = (
    r"g\.ply: element 'vertex': row 1: property 'opacity': value inf: infinite opacity logits: "
    r"\+inf in 3 rows \(first row 1\), read as opacity 1; -inf in 2 rows \(first row 2\), read as opacity 0 "
    r"\(splat-transform writes logit\(1\) = \+inf when an opacity rounds to 1; "
    r"our writer writes finite logits\)"
)


def hand_written(
    path: Path, opacity: np.ndarray = OPACITY, text: bool = False, byte_order: str = "<", opacity_dtype: str = "f4"
) -> np.ndarray:
    """A splat-transform-like PLY written with plyfile (not by our writer); returns its rows."""
    n = len(opacity)
    rows = np.zeros(n, [(name, opacity_dtype if name == "opacity" else "f4") for name in NAMES])
    rng = np.random.default_rng(0)
    for name in NAMES:
        if name != "opacity":
            rows[name] = rng.normal(size=n) * 0.2
    rows["rot_0"] += 1.0
    rows["opacity"] = opacity
    PlyData([PlyElement.describe(rows, "vertex")], text=text, byte_order=byte_order).write(str(path))
    return rows


def _one_warning(record: pytest.WarningsRecorder) -> None:
    mine = [w for w in record if "infinite opacity logits" in str(w.message)]
    assert len(mine) == 1 and issubclass(mine[0].category, UserWarning), [str(w.message) for w in record]


VARIANTS = {
    "binary little-endian": {},
    "binary big-endian": {"byte_order": ">"},
    "ascii": {"text": True},
    "double opacity": {"opacity_dtype": "f8"},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_infinite_opacity_logits_read_as_1_and_0_with_one_warning(variant: str, tmp_path: Path) -> None:
    path = tmp_path / "g.ply"
    rows = hand_written(path, **VARIANTS[variant])
    with pytest.warns(UserWarning, match=WARNING) as record:
        asset = animus3d_io.load(path)
    _one_warning(record)
    alpha = asset.splats.opacities
    assert alpha.dtype == np.float32
    np.testing.assert_array_equal(alpha[[1, 3, 5]], 1.0)
    np.testing.assert_array_equal(alpha[[2, 6]], 0.0)
    finite = [0, 4, 7]
    np.testing.assert_array_equal(alpha[finite], sigmoid(rows["opacity"][finite].astype(np.float32)))
    np.testing.assert_array_equal(asset.splats.means[:, 0], rows["x"])  # the other values read as usual
    assert animus3d_io.validate(asset) == []  # α = 0 and α = 1 are valid opacities


def test_the_warning_counts_each_sign_even_when_one_is_absent(tmp_path: Path) -> None:
    path = tmp_path / "g.ply"
    hand_written(path, opacity=np.array([0.0, 1.0, 0.5, np.inf]))
    with pytest.warns(
        UserWarning,
        match=r"g\.ply: element 'vertex': row 3: property 'opacity': value inf: "
        r"infinite opacity logits: \+inf in 1 row \(first row 3\), read as opacity "
        r"1; -inf in 0 rows, read as opacity 0",
    ) as record:
        splats, _ = ply.read_splats(path)
    _one_warning(record)
    assert splats.opacities[3] == 1.0


def test_infinite_opacities_in_many_chunks_make_one_warning(tmp_path: Path) -> None:
    """The body is decoded in 1 MiB chunks; the counts and the first row span all of them."""
    n = 40_000  # 68 bytes a row: three chunks
    opacity = np.zeros(n)
    opacity[[17_000, 39_999]] = -np.inf
    opacity[[20_001, 25_000, 38_000]] = np.inf
    path = tmp_path / "g.ply"
    hand_written(path, opacity=opacity)
    with pytest.warns(
        UserWarning,
        match=r"row 17000: property 'opacity': value -inf: infinite opacity logits: "
        r"\+inf in 3 rows \(first row 20001\), read as opacity 1; -inf in 2 rows "
        r"\(first row 17000\)",
    ) as record:
        splats, _ = ply.read_splats(path)
    _one_warning(record)
    assert splats.opacities.sum() == 3.0 + (n - 5) * 0.5


def test_validate_file_lists_infinite_opacities_as_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "g.ply"
    hand_written(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # listed, not warned
        problems = ply.validate_file(path)
    assert [(p.severity, p.attribute, p.index, p.value, p.count) for p in problems] == [
        ("warning", "vertex.opacity", 1, np.inf, 5)
    ]
    assert re.search(r"infinite opacity logits: \+inf in 3 rows", problems[0].message)


def test_an_asset_read_from_infinite_logits_is_written_with_finite_ones(tmp_path: Path) -> None:
    src, out = tmp_path / "g.ply", tmp_path / "out.ply"
    hand_written(src)
    with pytest.warns(UserWarning, match="infinite opacity logits"):
        asset = animus3d_io.load(src)
    for ascii in (False, True):
        animus3d_io.save(asset, out, ascii=ascii)
        raw = PlyData.read(str(out))["vertex"].data  # read back independently of our reader
        for name in raw.dtype.names:
            assert np.all(np.isfinite(raw[name])), name
        # α = 1 → logit(1 − 2⁻²⁴), α = 0 → logit(2⁻¹²⁶): the documented endpoints of activations.logit
        np.testing.assert_array_equal(raw["opacity"][[1, 3, 5]], np.float32(16.635532))
        np.testing.assert_array_equal(raw["opacity"][[2, 6]], np.float32(-87.33655))
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # nothing left to warn about
            back = animus3d_io.load(out)
        np.testing.assert_array_equal(back.splats.opacities[[1, 3, 5]], np.nextafter(np.float32(1), np.float32(0)))
        zero = back.splats.opacities[[2, 6]]
        assert np.all((zero > 0) & (zero <= np.finfo(np.float32).tiny))
        animus3d_io.save(back, tmp_path / "again.ply", ascii=ascii)  # the endpoints are a fixed point
        again = PlyData.read(str(tmp_path / "again.ply"))["vertex"].data
        np.testing.assert_array_equal(again["opacity"][[1, 2, 3, 5, 6]], raw["opacity"][[1, 2, 3, 5, 6]])


def _set_opacity(path: Path, row: int, value: float) -> None:
    data = PlyData.read(str(path))
    rows = data["vertex"].data.copy()
    rows["opacity"][row] = value
    PlyData([PlyElement.describe(rows, "vertex")], comments=list(data.comments)).write(str(path))


def test_a_sequence_reads_infinite_opacities_through_the_same_code(tmp_path: Path) -> None:
    folder = tmp_path / "seq"
    animus3d_io.save(random_asset(n=4, frames=3, sh_degree=0), folder)
    _set_opacity(folder / "frame_0001.ply", 2, np.inf)
    _set_opacity(folder / "frame_0002.ply", 0, -np.inf)
    with pytest.warns(UserWarning) as record:
        asset = animus3d_io.load(folder)
    mine = [str(w.message) for w in record if "infinite opacity logits" in str(w.message)]
    assert len(mine) == 2, mine  # one per file, each naming its file
    assert re.search(
        r"seq/frame_0001\.ply: element 'vertex': row 2: property 'opacity': value inf: infinite "
        r"opacity logits: \+inf in 1 row \(first row 2\), read as opacity 1; -inf in 0 rows",
        mine[0],
    )
    assert re.search(
        r"seq/frame_0002\.ply: element 'vertex': row 0: property 'opacity': value -inf: .*"
        r"-inf in 1 row \(first row 0\), read as opacity 0",
        mine[1],
    )
    baked = asset.baked_motion()
    assert baked.opacities[1, 2] == 1.0 and baked.opacities[2, 0] == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        problems = ply_sequence.validate_file(folder)
    assert {(p.severity, p.attribute, p.index) for p in problems} == {
        ("warning", "frame_0001.ply:vertex.opacity", 2),
        ("warning", "frame_0002.ply:vertex.opacity", 0),
    }
