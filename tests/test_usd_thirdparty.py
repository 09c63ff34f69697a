"""Files written by NVIDIA's converter (PyPI ``gsplat2usd``, import name ``gsplat2USD``).

``pip install gsplat2usd`` (it pins numpy==2.3.1 but runs with newer numpy; install it with
``--no-deps`` to keep yours). Skipped when it is absent, or when the real third-party PLY fixture
is not beside the repository.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import animus3d_io as a3
from animus3d_io.activations import normalize_quats, sigmoid

pytest.importorskip("pxr")
plyfile = pytest.importorskip("plyfile")
usd = pytest.importorskip("animus3d_io.formats.usd")

FIXTURES = Path(__file__).resolve().parents[2] / "shared/fixtures/third_party"
PLY = FIXTURES / "donut_mipsplatting_sh0.ply"

try:
    import gsplat2USD  # noqa: F401

    HAVE_CONVERTER = True
except ImportError:
    HAVE_CONVERTER = False

pytestmark = [
    pytest.mark.skipif(not HAVE_CONVERTER, reason="gsplat2usd is not installed (pip install --no-deps gsplat2usd)"),
    pytest.mark.skipif(not PLY.is_file(), reason=f"third-party fixture {PLY} is absent"),
]

SUBSET = 400


@pytest.fixture(scope="module")
def small_ply(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """The first SUBSET splats of the real fixture (the converter's Python loops are slow)."""
    data = plyfile.PlyData.read(str(PLY))["vertex"].data[:SUBSET]
    path = tmp_path_factory.mktemp("ply") / "donut.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(data, "vertex")]).write(str(path))
    return path, data


def _convert(ply: Path, out: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "gsplat2USD", "-i", str(ply), "-o", str(out)], check=True, capture_output=True, text=True
    )


def test_read_converter_output(small_ply, tmp_path: Path) -> None:
    ply, v = small_ply
    out = tmp_path / "donut.usda"
    _convert(ply, out)
    asset = a3.load(out)
    assert asset.count == SUBSET and asset.splats.sh_degree == 0 and asset.motion is None
    assert asset.metadata.frame.code == "RUB"  # the converter writes upAxis Y and does not rotate
    np.testing.assert_array_equal(asset.splats.means, np.stack([v["x"], v["y"], v["z"]], axis=1))
    np.testing.assert_allclose(asset.splats.scales, np.exp(np.stack([v[f"scale_{i}"] for i in range(3)], 1)), rtol=1e-6)
    np.testing.assert_allclose(asset.splats.opacities, sigmoid(v["opacity"]), rtol=1e-6, atol=1e-7)
    quats, _ = normalize_quats(np.stack([v[f"rot_{i}"] for i in range(4)], axis=1))
    np.testing.assert_allclose(asset.splats.quats, quats, atol=1e-6)
    np.testing.assert_array_equal(asset.splats.sh[:, 0], np.stack([v[f"f_dc_{i}"] for i in range(3)], axis=1))


def test_converter_output_validates_with_only_the_extent_radius_warning(small_ply, tmp_path: Path) -> None:
    ply, _ = small_ply
    out = tmp_path / "donut.usdc"
    _convert(ply, out)
    problems = usd.validate_file(out)
    assert [p for p in problems if p.severity == "error"] == []
    assert any("3σ ellipsoids" in p.message for p in problems)  # its extent covers only the centres


def test_converter_usdz_fails_byte_alignment_and_ours_passes(small_ply, tmp_path: Path) -> None:
    from animus3d_io.formats.usd.usdz import package_problems

    ply, _ = small_ply
    theirs = tmp_path / "donut.usdz"
    _convert(ply, theirs)
    ours = tmp_path / "ours.usdz"
    a3.save(a3.load(theirs), ours)
    assert any("byte alignment" in p.message for p in package_problems(theirs))
    assert package_problems(ours) == []
