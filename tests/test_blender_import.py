"""Our USD and glTF files imported into real Blender (``bpy``), frame by frame.

Blender-as-a-module cannot live in the project environment (PyPI ``bpy`` 4.5 needs its own
CPython 3.11 venv and is ~400 MB), so these tests run ``tools/blender/check_blender_import.py``
through the Python named by ``ANIMUS3D_BPY_PYTHON`` and check its JSON report::

    python3.11 -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy==4.5.15
    ANIMUS3D_BPY_PYTHON=/tmp/bpyenv/bin/python python -m pytest tests/test_blender_import.py -q

Without the variable every test is skipped (CI does not install Blender). See docs/blender.md.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import animus3d_io as a3
from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.formats.usd.geometry import display_colors, widths_from_scales
from animus3d_io.motion import BakedMotion
from animus3d_io.samples import figure_splats
from animus3d_io.transforms import convert_frame

BPY_PYTHON = os.environ.get("ANIMUS3D_BPY_PYTHON")
SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "blender" / "check_blender_import.py"
pytestmark = pytest.mark.skipif(
    not BPY_PYTHON,
    reason="ANIMUS3D_BPY_PYTHON is not set: point it at a Python with Blender's bpy module "
    "(python3.11 -m venv /tmp/bpyenv && /tmp/bpyenv/bin/pip install bpy==4.5.15)",
)

FRAMES = 8
POSITION_TOL = 1e-5
"""World positions: Blender evaluates in float32 (USD's Y-up → Z-up rotation matrix is not exact)."""
COLOR_8BIT_TOL = 1.0 / 255 + 2e-3
"""glTF COLOR_0 is 8-bit; Blender stores it as a byte colour (sRGB-encoded), re-rounding once more."""

FILES = {
    "fig.usda": {},
    "fig.usdc": {},
    "fig.usdz": {},
    "fig_zup.usdc": {"up_axis": "Z"},
    "fig_nofallback.usda": {"fallback": False},
    "fig_morph.glb": {"animation": "morph"},
    "fig_morph_embedded.gltf": {"animation": "morph", "buffer": "embedded"},
    "fig_flipbook.glb": {"animation": "flipbook"},
}


def _asset(fps: float) -> SplatAsset:
    """A 232-splat figure (RDF, like our PLYs) turning about its vertical axis while moving."""
    s = figure_splats().subset(slice(None, None, 8))
    offsets = []
    for k in range(FRAMES):
        a = 0.25 * k
        rot = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        moved = s.means.astype(np.float64) @ rot.T + np.array([0.1, -0.05, 0.02]) * k
        offsets.append(moved - s.means)
    motion = BakedMotion(times=np.arange(FRAMES) / fps, offsets=np.asarray(offsets, np.float32))
    return SplatAsset(s, motion, Metadata(name="figure", fps=fps))


def _run_blender(folder: Path, fps: float) -> dict[str, dict[str, Any]]:
    asset = _asset(fps)
    for name, options in FILES.items():
        a3.save(asset, folder / name, **options)
    # Blender's world frame: x right, y forward (into the screen), z up = our RFU.
    blender = convert_frame(asset, "RFU")
    baked = blender.baked_motion()
    np.savez(
        folder / "expected.npz",
        times=baked.times,
        positions=np.stack([baked.frame(k, blender.splats).means for k in range(FRAMES)]),
        fps=fps,
        colors=display_colors(asset.splats.sh[:, 0, :], asset.metadata.color_space),
        radii=widths_from_scales(asset.splats.scales) / 2.0,
    )
    files = [str(folder / name) for name in FILES]
    cmd = [BPY_PYTHON, str(SCRIPT), *files, "--expect", str(folder / "expected.npz"), "--render", str(folder / "png")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
    report = json.loads(done.stdout)
    assert report["blender"].startswith("4.5"), report["blender"]
    return {Path(r["file"]).name: r for r in report["files"]}


@pytest.fixture(scope="module", params=[24.0, 10.0], ids=["24fps", "10fps"])
def reports(request, tmp_path_factory) -> tuple[float, dict[str, dict[str, Any]]]:
    fps = request.param
    return fps, _run_blender(tmp_path_factory.mktemp(f"blender{fps:g}"), fps)


def _objects(report: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [o for o in report["objects"] if o["type"] == kind]


@pytest.mark.parametrize("name", ["fig.usda", "fig.usdc", "fig.usdz", "fig_zup.usdc"])
def test_usd_fallback_points_animate_with_our_positions(reports, name: str) -> None:
    fps, by_name = reports
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None
    assert r["warnings"] == []
    # The ParticleField prim is dropped without a word; the Points fallback is the only object.
    assert [o["name"] for o in r["objects"]] == ["FallbackPoints"]
    (points,) = _objects(r, "POINTCLOUD")
    assert points["points"] == 232 and points["modifiers"] == ["MESH_SEQUENCE_CACHE"]
    assert points["cache"]["object_path"] == "/figure/FallbackPoints"
    assert {"displayColor", "displayOpacity", "radius"} <= set(points["attributes"])
    # The importer sets the frame range to the time codes, 1:1, and keeps the scene's 24 fps.
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (0, FRAMES - 1)
    assert r["scene"]["fps"] == 24.0
    cmp = r["comparison"]
    assert cmp["playback_speed"] == pytest.approx(24.0 / fps)
    assert [f["blender_frame"] for f in cmp["frames"]] == list(range(FRAMES))
    assert all(f["displayed"] == ["FallbackPoints"] and f["count"] == 232 for f in cmp["frames"])
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    assert cmp["colors_max_abs_error"] < 1e-6
    assert cmp["radii_max_abs_error"] < 1e-7
    assert r["animates"]
    assert r["render"]["covered_fraction"] > 0.0  # a point cloud renders as spheres


def test_usd_without_fallback_imports_no_geometry(reports) -> None:
    _, by_name = reports
    r = by_name["fig_nofallback.usda"]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [(o["name"], o["type"]) for o in r["objects"]] == [("figure", "EMPTY")]
    assert r["comparison"]["max_abs_error"] is None
    assert all(f["count"] == 0 for f in r["comparison"]["frames"])


@pytest.mark.parametrize("name", ["fig_morph.glb", "fig_morph_embedded.gltf"])
def test_gltf_morph_targets_become_animated_shape_keys(reports, name: str) -> None:
    fps, by_name = reports
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None and r["warnings"] == []
    (mesh,) = _objects(r, "MESH")
    assert (mesh["points"], mesh["edges"], mesh["faces"]) == (232, 0, 0)  # loose vertices only
    assert mesh["shape_keys"] == ["Basis", *[f"frame_{k:04d}" for k in range(FRAMES)]]
    curves = mesh["shape_key_animation"]
    assert [c["data_path"] for c in curves] == [f'key_blocks["frame_{k:04d}"].value' for k in range(FRAMES)]
    # Keys at time · scene fps (24), not at integer frames when the asset's fps differs.
    np.testing.assert_allclose(curves[0]["key_frames"], np.arange(FRAMES) * 24.0 / fps, rtol=1e-6)
    assert {i for c in curves for i in c["interpolation"]} == {"LINEAR"}
    # The importer leaves the scene's frame range (1..250) alone.
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 250)
    cmp = r["comparison"]
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    assert cmp["colors_max_abs_error"] < COLOR_8BIT_TOL
    assert r["animates"]
    assert r["render"]["covered_fraction"] == 0.0  # loose vertices do not render


def test_gltf_flipbook_shows_one_frame_node_at_a_time(reports) -> None:
    _, by_name = reports
    r = by_name["fig_flipbook.glb"]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    meshes = _objects(r, "MESH")
    assert [m["name"] for m in meshes] == [f"frame_{k:04d}" for k in range(FRAMES)]
    assert all(m["parent"] == "figure" and m["points"] == 232 for m in meshes)
    for m in meshes:
        assert {c["data_path"] for c in m["object_animation"]} == {"scale"}
        assert {i for c in m["object_animation"] for i in c["interpolation"]} == {"CONSTANT"}
    cmp = r["comparison"]
    assert [f["displayed"] for f in cmp["frames"]] == [[f"frame_{k:04d}"] for k in range(FRAMES)]
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    # Between keys the previous frame stays on (STEP), never two at once.
    assert all(len(s["displayed"]) == 1 for s in r["sampled_frames"])
    assert r["animates"]
