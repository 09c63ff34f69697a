"""Independent checks with npm tools: the Khronos glTF-Validator and splat-transform's GLB writer."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io.activations import exp_scale, normalize_quats, sigmoid
from animus3d_io.transforms import rotate_sh, transform_quats
from tests.strategies import random_asset

ROOT = Path(__file__).resolve().parents[1]
NODE_DIR = ROOT / "tools" / "node"
FIXTURES = Path(__file__).resolve().parents[2] / "shared/fixtures/third_party"
IGNORED = {"MESH_PRIMITIVE_INVALID_ATTRIBUTE"}  # the validator predates KHR_gaussian_splatting (one per attribute)

pytestmark = [
    pytest.mark.node,
    pytest.mark.skipif(
        not (NODE_DIR / "node_modules").is_dir() or shutil.which("node") is None,
        reason="tools/node/node_modules is absent (run: npm ci --prefix tools/node) or node missing",
    ),
]


def khronos_report(path: Path) -> dict:
    out = subprocess.run(
        ["node", str(NODE_DIR / "validate_gltf.mjs"), str(path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return json.loads(out.stdout)


def errors(report: dict) -> list[dict]:
    return [m for m in report["issues"]["messages"] if m["severity"] == 0 and m["code"] not in IGNORED]


@pytest.mark.parametrize(
    ("suffix", "opts", "frames"),
    [
        ("glb", {}, 0),
        ("glb", {}, 3),
        ("glb", {"animation": "flipbook"}, 3),
        ("gltf", {}, 2),
        ("gltf", {"buffer": "embedded", "animation": "flipbook"}, 2),
        ("glb", {"rotation": "byte", "opacity": "ubyte", "scale": "ushort"}, 2),
        ("glb", {"rotation": "short", "opacity": "ushort", "scale": "ubyte", "animation": "flipbook"}, 2),
        ("glb", {"sh_degree": 0, "color_fallback": False}, 2),
    ],
    ids=["static", "morph", "flipbook", "gltf-bin", "gltf-embedded", "quant-a", "quant-b-flipbook", "sh0"],
)
def test_khronos_validator_accepts_our_files(tmp_path: Path, suffix: str, opts: dict, frames: int) -> None:
    # σ in [0.01, 1]: the quantized scale encodings need σ ≤ 1
    asset = random_asset(1, n=30, sh_degree=3, frames=frames, extras=("tag",), scale_range=(0.01, 1.0))
    asset = asset.replace(splats=asset.splats.replace(scales=asset.splats.scales * 0.9))
    path = tmp_path / f"v.{suffix}"
    animus3d_io.save(asset, path, **opts)
    report = khronos_report(path)
    assert errors(report) == []
    invalid = [m for m in report["issues"]["messages"] if m["code"] in IGNORED]
    assert invalid and all("KHR_gaussian_splatting:" in m["pointer"] for m in invalid)
    assert report["info"]["animationCount"] == (1 if frames else 0)


def _splat_transform(src: Path, dst: Path) -> None:
    exe = NODE_DIR / "node_modules" / ".bin" / "splat-transform"
    subprocess.run([str(exe), "-q", "-w", str(src), str(dst)], check=True, capture_output=True, timeout=300)


def _ply_arrays(path: Path) -> dict[str, np.ndarray]:
    """The PLY read independently with plyfile (raw values activated here)."""
    plyfile = pytest.importorskip("plyfile")
    v = plyfile.PlyData.read(str(path))["vertex"].data
    names = v.dtype.names
    rest = sorted((n for n in names if n.startswith("f_rest_")), key=lambda n: int(n[7:]))
    k = len(rest) // 3 + 1
    dc = np.stack([v[f"f_dc_{i}"] for i in range(3)], 1)
    sh = dc[:, None, :]
    if rest:
        sh = np.concatenate([sh, np.stack([v[n] for n in rest], 1).reshape(-1, 3, k - 1).transpose(0, 2, 1)], 1)
    quats, _ = normalize_quats(np.stack([v[f"rot_{i}"] for i in range(4)], 1))
    return {
        "means": np.stack([v["x"], v["y"], v["z"]], 1),
        "sh": sh,
        "quats": quats,
        "scales": exp_scale(np.stack([v[f"scale_{i}"] for i in range(3)], 1)),
        "opacities": sigmoid(v["opacity"]),
    }


def _sh3_ply(path: Path, n: int = 40) -> None:
    plyfile = pytest.importorskip("plyfile")
    rng = np.random.default_rng(7)
    names = ["x", "y", "z"] + [f"f_dc_{i}" for i in range(3)] + [f"f_rest_{i}" for i in range(45)] + ["opacity"]
    names += [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
    arr = np.zeros(n, dtype=[(k, "<f4") for k in names])
    for k in names:
        arr[k] = rng.normal(size=n) * (0.3 if k.startswith("scale") else 1.0)
    plyfile.PlyData([plyfile.PlyElement.describe(arr, "vertex")]).write(str(path))


@pytest.mark.parametrize("source", ["donut", "sh3"])
def test_we_read_splat_transform_glb(tmp_path: Path, source: str) -> None:
    """splat-transform turns PLY data 180° about Z; our reader returns exactly that, SH rotated alike."""
    if source == "donut":
        ply = FIXTURES / "donut_mipsplatting_sh0.ply"
        if not ply.is_file():
            pytest.skip(f"third-party fixture absent: {ply}")
    else:
        ply = tmp_path / "sh3.ply"
        _sh3_ply(ply)
    glb = tmp_path / "st.glb"
    _splat_transform(ply, glb)
    asset = animus3d_io.load(glb)
    assert asset.metadata.frame.code == "RUB"
    ref = _ply_arrays(ply)
    rz = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(asset.splats.means, ref["means"] @ rz.T, atol=1e-6)
    np.testing.assert_allclose(asset.splats.sh, rotate_sh(ref["sh"], rz), atol=1e-5)
    dots = np.abs(np.sum(asset.splats.quats.astype(np.float64) * transform_quats(ref["quats"], rz), 1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-5)
    np.testing.assert_allclose(asset.splats.scales, ref["scales"], rtol=1e-5)
    np.testing.assert_allclose(asset.splats.opacities, ref["opacities"], atol=1e-6)
    assert errors(khronos_report(glb)) == []  # and theirs passes the same check as ours
