"""Files written by other tools, read by ours (issue 10).

- **splat-transform 3.10** (npm, ``tools/node``): its CLI converts, in the test, our SH-degree-2
  PLY of the sample figure and the real Mip-Splatting donut (SH 0,
  ``/work/shared/fixtures/third_party``) to its own PLY (its property order:
  ``x y z rot_* scale_* opacity f_dc_* f_rest_* [nx ny nz]``) and to its GLB. Our reader must return
  the source splats: the PLY bit for bit, the GLB turned 180° about Z (splat-transform's placement
  of PLY data) and, within float32 rounding, equal to our own GLB written with
  ``orientation="splat-transform"``.
- **OpenUSD's reference converter** ``py3dgsPlyToUsd.py``: its output for a 32-splat PLY of ours is
  committed in ``tests/data/third_party/openusd_py3dgsPlyToUsd/`` (README: tool, commit, licence,
  command). Our reader must return the source PLY's values, and its SH primvar must carry the
  ``interpolation`` and ``elementSize`` our writer writes.
- NVIDIA's ``gsplat2usd`` is covered by ``tests/test_usd_thirdparty.py`` (it runs the converter).

What differs from the source, and is asserted: splat-transform's PLY drops our header comments
(frame, name, colour space), so the file reads with the PLY defaults (RDF, the file's stem) and
our zero filler normals come back as ``nx ny nz`` extras; its GLB has no ``ANIMUS3D_splat_asset``
extension. The OpenUSD converter copies the PLY numbers into a ``upAxis = "Y"`` stage without a
frame change, so RDF data reads as RUB (upside down), and its extent covers the centres only.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from plyfile import PlyData

import animus3d_io
from animus3d_io import CoordinateFrame, Metadata, SplatAsset
from animus3d_io.activations import exp_scale, normalize_quats, sigmoid
from animus3d_io.samples import figure_splats
from animus3d_io.transforms import rotate_sh, transform_quats

ROOT = Path(__file__).resolve().parents[1]
SPLAT_TRANSFORM = ROOT / "tools/node/node_modules/@playcanvas/splat-transform/bin/cli.mjs"
DONUT = ROOT.parent / "shared/fixtures/third_party/donut_mipsplatting_sh0.ply"
OPENUSD = ROOT / "tests/data/third_party/openusd_py3dgsPlyToUsd"
RZ = np.diag([-1.0, -1.0, 1.0])
"""splat-transform's GLB turns PLY data 180° about Z."""


def _same_rotation(got: np.ndarray, want: np.ndarray, atol: float = 0.0) -> None:
    """Unit quaternions ``[N, 4]`` equal up to sign (q and −q are one rotation)."""
    flip = np.sum(got.astype(np.float64) * want, axis=-1) < 0
    np.testing.assert_allclose(np.where(flip[:, None], -got, got), want, rtol=0, atol=atol)


# -------------------------------------------------------------------------- splat-transform 3.10
no_splat_transform = pytest.mark.skipif(
    shutil.which("node") is None or not SPLAT_TRANSFORM.is_file(),
    reason="node or splat-transform is not installed (npm ci --prefix tools/node)",
)


def _splat_transform(*args: str | Path) -> str:
    res = subprocess.run(
        ["node", str(SPLAT_TRANSFORM), *map(str, args)], capture_output=True, text=True, timeout=300, check=True
    )
    return res.stdout + res.stderr  # it prints its version on stderr


def _figure_sh2(path: Path) -> None:
    """Our PLY of the sample figure with SH degree 2 (random higher bands, so the SH order matters)."""
    s = figure_splats(seed=0, sh_degree=2)
    sh = np.asarray(s.sh, np.float64).copy()
    sh[:, 1:] = np.random.default_rng(3).normal(scale=0.2, size=sh[:, 1:].shape)
    asset = SplatAsset(s.replace(sh=sh.astype(np.float32)), None, Metadata(name="fig", frame=CoordinateFrame("RDF")))
    animus3d_io.save(asset, path)


@pytest.fixture(scope="module")
def converted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Path]]:
    """source → {"src", "ply", "glb"}: the source PLY and what splat-transform made of it."""
    version = _splat_transform("--version")
    assert version.startswith("splat-transform v3.10."), version
    out: dict[str, dict[str, Path]] = {}
    folder = tmp_path_factory.mktemp("splat_transform")
    _figure_sh2(folder / "figure_sh2.ply")
    sources = {"figure_sh2": folder / "figure_sh2.ply"}
    if DONUT.is_file():
        sources["donut"] = DONUT
    for name, src in sources.items():
        out[name] = {"src": src, "ply": folder / f"{name}_st.ply", "glb": folder / f"{name}_st.glb"}
        for kind in ("ply", "glb"):
            _splat_transform("-q", "-w", src, out[name][kind])
    return out


def _source(converted: dict, name: str) -> dict[str, Path]:
    if name not in converted:
        pytest.skip(f"third-party fixture {DONUT} is absent")
    return converted[name]


ST_ORDER = {
    "figure_sh2": [
        "x",
        "y",
        "z",
        "rot_0",
        "rot_1",
        "rot_2",
        "rot_3",
        "scale_0",
        "scale_1",
        "scale_2",
        "opacity",
        "f_dc_0",
        "f_dc_1",
        "f_dc_2",
        *[f"f_rest_{i}" for i in range(24)],
        "nx",
        "ny",
        "nz",
    ]
}
ST_ORDER["donut"] = ST_ORDER["figure_sh2"][:14]


@pytest.mark.node
@no_splat_transform
@pytest.mark.parametrize("name", ["figure_sh2", "donut"])
def test_we_read_splat_transform_ply(converted: dict, name: str) -> None:
    files = _source(converted, name)
    raw = PlyData.read(str(files["ply"]))
    assert list(raw["vertex"].data.dtype.names) == ST_ORDER[name]  # its own order, not INRIA's
    assert raw.comments == []  # our frame / name / colour-space comments are gone
    src, got = animus3d_io.load(files["src"]), animus3d_io.load(files["ply"])
    assert got.metadata.frame.code == "RDF" and got.metadata.name == files["ply"].stem  # the PLY defaults
    assert got.count == src.count and got.splats.sh_degree == src.splats.sh_degree == (2 if name != "donut" else 0)
    for attr in ("means", "scales", "opacities", "sh"):  # raw float32 values copied: bit for bit
        np.testing.assert_array_equal(getattr(got.splats, attr), getattr(src.splats, attr), err_msg=attr)
    _same_rotation(got.splats.quats, src.splats.quats)
    if name == "figure_sh2":  # our writer's zero filler normals, kept by splat-transform, read back as extras
        assert sorted(got.splats.extras) == ["nx", "ny", "nz"]
        assert all(not np.any(v) for v in got.splats.extras.values())
    else:
        assert got.splats.extras == {}


@pytest.mark.node
@no_splat_transform
@pytest.mark.parametrize("name", ["figure_sh2", "donut"])
def test_we_read_splat_transform_glb(converted: dict, name: str, tmp_path: Path) -> None:
    files = _source(converted, name)
    src = animus3d_io.load(files["src"]).splats
    glb = animus3d_io.load(files["glb"])
    assert glb.metadata.frame.code == "RUB" and glb.motion is None
    assert glb.metadata.provenance["generator"].startswith("splat-transform 3.10.")
    g = glb.splats
    assert g.count == src.count and g.sh_degree == src.sh_degree
    # turned 180° about Z: exact sign flips of positions and SH; activated values within float32 rounding
    np.testing.assert_array_equal(g.means, src.means * [-1, -1, 1])
    np.testing.assert_allclose(g.sh, rotate_sh(src.sh, RZ), rtol=0, atol=1e-6)
    _same_rotation(g.quats, transform_quats(src.quats, RZ), atol=2e-7)
    np.testing.assert_allclose(g.scales, src.scales, rtol=1e-6)
    np.testing.assert_allclose(g.opacities, src.opacities, rtol=0, atol=1e-7)
    # ours with orientation="splat-transform" holds the same numbers
    ours = tmp_path / "ours.glb"
    animus3d_io.save(animus3d_io.load(files["src"]), ours, orientation="splat-transform")
    o = animus3d_io.load(ours).splats
    np.testing.assert_array_equal(o.means, g.means)
    np.testing.assert_allclose(o.sh, g.sh, rtol=0, atol=1e-6)
    _same_rotation(o.quats, g.quats.astype(np.float64), atol=2e-7)
    np.testing.assert_allclose(o.scales, g.scales, rtol=1e-6)
    np.testing.assert_allclose(o.opacities, g.opacities, rtol=0, atol=1e-7)


# -------------------------------------------------------------------------- OpenUSD py3dgsPlyToUsd.py
def _openusd_files() -> tuple[Path, Path]:
    pytest.importorskip("pxr")
    pytest.importorskip("animus3d_io.formats.usd")
    return OPENUSD / "figure32_sh3.ply", OPENUSD / "figure32_sh3_openusd.usda"


def test_we_read_openusd_reference_converter_output() -> None:
    ply, usda = _openusd_files()
    src = animus3d_io.load(ply)
    got = animus3d_io.load(usda)
    assert got.count == 32 and got.splats.sh_degree == 3 and got.motion is None
    assert got.metadata.name == "figure32_sh3" and got.metadata.meters_per_unit == 1.0
    # upAxis Y, the RDF numbers copied unchanged: read as RUB
    assert src.metadata.frame.code == "RDF" and got.metadata.frame.code == "RUB"
    s, g = src.splats, got.splats
    np.testing.assert_array_equal(g.means, s.means)
    np.testing.assert_array_equal(g.sh, s.sh)  # channel-major f_rest reordered per coefficient, exactly
    np.testing.assert_allclose(g.scales, s.scales, rtol=1e-6)
    np.testing.assert_allclose(g.opacities, s.opacities, rtol=0, atol=1e-7)
    _same_rotation(g.quats, s.quats, atol=2e-7)
    # and against the raw PLY, read independently with plyfile
    v = PlyData.read(str(ply))["vertex"].data
    np.testing.assert_allclose(g.scales, exp_scale(np.stack([v[f"scale_{i}"] for i in range(3)], 1)), rtol=1e-6)
    np.testing.assert_allclose(g.opacities, sigmoid(v["opacity"]), rtol=0, atol=1e-7)
    q, _ = normalize_quats(np.stack([v[f"rot_{i}"] for i in range(4)], 1))
    _same_rotation(g.quats, q.astype(np.float64), atol=2e-7)
    rest = np.stack([v[f"f_rest_{i}"] for i in range(45)], 1).reshape(-1, 3, 15).transpose(0, 2, 1)
    np.testing.assert_array_equal(g.sh[:, 1:], rest)


def test_openusd_converter_sh_primvar_matches_ours(tmp_path: Path) -> None:
    ply, usda = _openusd_files()
    from pxr import Usd, UsdGeom

    from animus3d_io.formats import usd

    ours = tmp_path / "ours.usda"
    animus3d_io.save(animus3d_io.load(ply), ours)

    def sh_primvar(path: Path) -> tuple[str, int, int]:
        stage = Usd.Stage.Open(str(path))
        prim = next(p for p in stage.Traverse() if p.GetTypeName() == "ParticleField3DGaussianSplat")
        pv = UsdGeom.Primvar(prim.GetAttribute("radiance:sphericalHarmonicsCoefficients"))
        return pv.GetInterpolation(), pv.GetElementSize(), prim.GetAttribute("radiance:sphericalHarmonicsDegree").Get()

    assert sh_primvar(usda) == sh_primvar(ours) == ("vertex", 16, 3)
    stage = Usd.Stage.Open(str(usda))
    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    problems = usd.validate_file(usda)
    assert [p for p in problems if p.severity == "error"] == []
    assert [p.attribute for p in problems] == ["/figure32_sh3.extent"]  # its extent bounds the centres only
    assert "3σ ellipsoids" in problems[0].message
