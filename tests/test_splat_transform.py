"""splat-transform 3.10 (npm, ``tools/node``) given each of our outputs, for docs/compatibility.md.

Our single PLY is checked value by value in ``tests/test_ply.py::test_splat_transform_reads_our_ply``.
Here: every frame file of a PLY sequence converts like a single PLY (its CSV holds our values, its
PLY reads back to our frame), while the sequence folder, its manifest, USD and glTF are refused as
"Unsupported input file type" (splat-transform reads no glTF and no USD; it writes GLB only).
"""

from __future__ import annotations

import csv
import importlib.util
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

import animus3d_io
from tests.strategies import random_asset

ROOT = Path(__file__).resolve().parents[1]
SPLAT_TRANSFORM = ROOT / "tools/node/node_modules/@playcanvas/splat-transform/bin/cli.mjs"

pytestmark = [
    pytest.mark.node,
    pytest.mark.skipif(
        shutil.which("node") is None or not SPLAT_TRANSFORM.is_file(),
        reason="node or splat-transform is not installed (npm ci --prefix tools/node)",
    ),
]


def _run(src: Path, dst: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["node", str(SPLAT_TRANSFORM), "-q", "-w", str(src), str(dst)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    asset = random_asset(seed=4, n=24, sh_degree=2, frames=3)
    folder = tmp_path_factory.mktemp("ours")
    paths = {
        "seq": folder / "seq",
        "usdc": folder / "a.usdc",
        "usda": folder / "a.usda",
        "flipbook": folder / "a.glb",
        "morph": folder / "a_morph.glb",
    }
    animus3d_io.save(asset, paths["seq"])
    animus3d_io.save(asset, paths["flipbook"])
    animus3d_io.save(asset, paths["morph"], animation="morph")
    if importlib.util.find_spec("fourdgs") is not None:
        paths["4dgs"] = folder / "a.4dgs"
        with warnings.catch_warnings():  # what a keyframe-delta file cannot hold is said in a warning
            warnings.simplefilter("ignore")
            animus3d_io.save(asset, paths["4dgs"])
    if importlib.util.find_spec("pxr") is not None:
        animus3d_io.save(asset, paths["usdc"])
        animus3d_io.save(asset, paths["usda"])
    else:  # usd-core absent: those cases skip
        del paths["usdc"], paths["usda"]
    return paths


def test_version_is_3_10() -> None:
    res = subprocess.run(["node", str(SPLAT_TRANSFORM), "--version"], capture_output=True, text=True, timeout=60)
    assert re.match(r"splat-transform v3\.10\.\d+", res.stdout + res.stderr), res.stdout + res.stderr


@pytest.mark.parametrize("frame", [0, 2])
def test_each_sequence_frame_converts_like_a_single_ply(outputs: dict[str, Path], tmp_path: Path, frame: int) -> None:
    src = outputs["seq"] / f"frame_{frame:04d}.ply"
    for out in (tmp_path / "f.csv", tmp_path / "f.ply"):
        res = _run(src, out)
        assert res.returncode == 0, res.stderr
    raw = PlyData.read(str(src))["vertex"].data
    with open(tmp_path / "f.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(raw)
    for name in raw.dtype.names:
        np.testing.assert_array_equal(np.array([float(r[name]) for r in rows], np.float32), raw[name], err_msg=name)
    ours, theirs = animus3d_io.load(src).splats, animus3d_io.load(tmp_path / "f.ply").splats
    for attr in ("means", "quats", "scales", "opacities", "sh"):
        np.testing.assert_array_equal(getattr(theirs, attr), getattr(ours, attr), err_msg=attr)


@pytest.mark.parametrize("output", ["seq", "seq/sequence.json", "usdc", "usda", "flipbook", "morph", "4dgs"])
def test_the_rest_is_refused_as_unsupported(outputs: dict[str, Path], tmp_path: Path, output: str) -> None:
    key, _, rest = output.partition("/")
    if key not in outputs:
        pytest.skip(f"{key}: its library (usd-core or fourdgs) is not installed")
    src = outputs[key] / rest if rest else outputs[key]
    res = _run(src, tmp_path / "out.ply")
    assert res.returncode != 0 and "Unsupported input file type" in res.stderr, (res.returncode, res.stderr)
    assert not (tmp_path / "out.ply").exists()
