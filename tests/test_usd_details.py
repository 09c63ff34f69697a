"""USD details other tools rely on: the SH primvar as OpenUSD's converter writes it, stage units and up axis
always authored, and a clear error on a usd-core without the splat schema (< 26.3).

Checked with plain pxr, not our reader.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdGeom

import animus3d_io
from animus3d_io.errors import MissingDependencyError
from animus3d_io.formats.usd import MIN_USD_VERSION, check_usd_version
from animus3d_io.transforms import convert_frame
from tests.strategies import random_asset

ROOT = Path(__file__).resolve().parents[1]
SH = "radiance:sphericalHarmonicsCoefficients"


def _splat_prim(stage: Usd.Stage) -> Usd.Prim:
    prims = [p for p in stage.Traverse() if p.GetTypeName() == "ParticleField3DGaussianSplat"]
    assert len(prims) == 1
    return prims[0]


# ------------------------------------------------------------------------ SH primvar (py3dgsPlyToUsd.py)
@pytest.mark.parametrize("degree", [0, 1, 2, 3])
@pytest.mark.parametrize("half", [False, True])
def test_sh_primvar_has_vertex_interpolation_and_element_size(tmp_path: Path, degree: int, half: bool) -> None:
    """OpenUSD's extras/imaging/examples/hdParticleField/py3dgsPlyToUsd.py sets, on the SH attribute,
    ``UsdGeom.Primvar(attr).SetElementSize((d+1)²)`` and ``SetInterpolation(UsdGeom.Tokens.vertex)``."""
    asset = random_asset(seed=degree, n=7, sh_degree=degree, frames=2)
    path = tmp_path / "a.usda"
    animus3d_io.save(asset, path, half=half)
    stage = Usd.Stage.Open(str(path))
    prim = _splat_prim(stage)
    attr = prim.GetAttribute(SH + ("h" if half else ""))
    assert attr.IsValid() and attr.HasAuthoredValue()
    primvar = UsdGeom.Primvar(attr)
    assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex == "vertex"
    assert primvar.GetElementSize() == (degree + 1) ** 2
    assert attr.GetMetadata("interpolation") == "vertex" and attr.GetMetadata("elementSize") == (degree + 1) ** 2
    assert len(attr.Get()) == 7 * primvar.GetElementSize()  # one element per splat
    back = animus3d_io.load(path)  # our reader still reads it (written Y-up, so compare in RUB)
    want = convert_frame(asset, back.metadata.frame).splats.sh
    np.testing.assert_allclose(back.splats.sh, want, rtol=1e-3 if half else 0, atol=1e-2 if half else 0)


# ------------------------------------------------------------------------ metersPerUnit and upAxis
@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usdz", ".usd"])
@pytest.mark.parametrize(
    ("frame", "options", "up", "mpu"),
    [
        ("RDF", {}, "Y", 1.0),
        ("RUB", {"fallback": False}, "Y", 0.01),
        ("RFU", {"half": True}, "Z", 1.0),
        ("RDF", {"up_axis": "Z", "fallback_purpose": "proxy"}, "Z", 0.01),  # 0.01 is USD's fallback: still authored
    ],
)
def test_every_stage_authors_meters_per_unit_and_up_axis(tmp_path: Path, suffix, frame, options, up, mpu) -> None:
    """Blender imports a stage without metersPerUnit at 0.01 scale."""
    asset = random_asset(seed=3, n=5, frames=2)
    asset = asset.replace(metadata=asset.metadata.replace(frame=frame, meters_per_unit=mpu))
    path = tmp_path / f"a{suffix}"
    animus3d_io.save(asset, path, **options)
    stage = Usd.Stage.Open(str(path))
    assert stage.HasAuthoredMetadata("metersPerUnit") and stage.HasAuthoredMetadata("upAxis")
    assert UsdGeom.GetStageMetersPerUnit(stage) == mpu and UsdGeom.GetStageUpAxis(stage) == up


def test_a_static_asset_authors_them_too(tmp_path: Path) -> None:
    path = tmp_path / "still.usdc"
    animus3d_io.save(random_asset(seed=4, n=3), path)
    stage = Usd.Stage.Open(str(path))
    assert stage.HasAuthoredMetadata("metersPerUnit") and stage.HasAuthoredMetadata("upAxis")


# ------------------------------------------------------------------------ usd-core >= 26.3
@pytest.mark.parametrize("version", [(0, 25, 5), (0, 25, 11), (0, 26, 2), (0, 24, 11)])
def test_an_old_usd_core_is_refused_naming_both_versions(version) -> None:
    text = f"{version[1]}.{version[2]}"
    with pytest.raises(MissingDependencyError) as caught:
        check_usd_version(version)
    message = str(caught.value)
    assert f"usd-core {text} is installed" in message and "usd-core >= 26.3 is required" in message
    assert "ParticleField3DGaussianSplat" in message and "pip install -U 'usd-core>=26.3'" in message
    assert isinstance(caught.value, ImportError)


@pytest.mark.parametrize("version", [(0, 26, 3), (0, 26, 11), (0, 27, 0)])
def test_a_new_enough_usd_core_passes(version) -> None:
    assert check_usd_version(version) == version


def test_the_installed_usd_core_passes() -> None:
    assert tuple(check_usd_version()[1:3]) >= MIN_USD_VERSION


def test_write_refuses_an_old_usd_core(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(Usd, "GetVersion", lambda: (0, 25, 5))
    path = tmp_path / "a.usdc"
    with pytest.raises(MissingDependencyError, match=r"usd-core 25\.5 is installed .*usd-core >= 26\.3 is required"):
        animus3d_io.save(random_asset(seed=1, n=3), path)
    assert not path.exists()


def test_import_refuses_an_old_usd_core(tmp_path: Path) -> None:
    path = tmp_path / "a.usda"
    animus3d_io.save(random_asset(seed=2, n=3), path)
    code = (
        "from pxr import Usd\n"
        "Usd.GetVersion = lambda: (0, 25, 5)\n"
        "import animus3d_io\n"
        "from animus3d_io.errors import MissingDependencyError\n"
        "try:\n"
        f"    animus3d_io.load({str(path)!r})\n"
        "except MissingDependencyError as exc:\n"
        "    print('refused:', exc)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "refused: format 'usd': usd-core 25.5 is installed" in res.stdout
    assert "usd-core >= 26.3 is required" in res.stdout


def test_pyproject_pins_the_usd_core_that_has_the_schema() -> None:
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    need = "usd-core>=" + ".".join(str(v) for v in MIN_USD_VERSION)
    assert need == "usd-core>=26.3"
    assert need in project["dependencies"] and need in project["optional-dependencies"]["usd"]
