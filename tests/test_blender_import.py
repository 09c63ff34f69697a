"""Our USD, glTF and PLY files imported into real Blender (``bpy``) 4.5 and 5.3, frame by frame.

Blender-as-a-module cannot live in the project environment (PyPI ``bpy`` 4.5 needs its own
CPython 3.11 venv, ``bpy`` 5.3 a CPython 3.13 one, ~400 MB each), so these tests run
``tools/blender/check_blender_import.py`` through the Pythons named by ``ANIMUS3D_BPY_PYTHON``
(Blender 4.5) and ``ANIMUS3D_BPY53_PYTHON`` (Blender 5.3) and check its JSON report::

    python3.11 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy==4.5.15
    python3.13 -m venv .venv-bpy53 && .venv-bpy53/bin/pip install bpy==5.3.1
    ANIMUS3D_BPY_PYTHON=.venv-bpy/bin/python ANIMUS3D_BPY53_PYTHON=.venv-bpy53/bin/python \\
        python -m pytest tests/test_blender_import.py -q

Without a variable that version's tests are skipped, saying why. See docs/blender.md.

What the two versions do with the same files:

- Blender 4.5 knows no splats: through the stage's ``fallbackPrimTypes`` it reads the
  ``ParticleField3DGaussianSplat`` prim as the animated ``Points`` prim it references.
- Blender 5.3 imports the splat prim as a ``GAUSSIAN_SPLAT`` point cloud, once (the referenced
  ``FallbackPoints`` is invisible), and the default (flipbook) glb as one splat object per frame;
  a morph-target glb makes its importer raise.
- Our PLY: 4.5 makes a Mesh of loose vertices with the raw PLY properties as float attributes,
  5.3 a ``GAUSSIAN_SPLAT`` point cloud; both place the file's x, y, z unchanged (no axis
  conversion). A PLY sequence does not play: each frame file is a static object.
- Both show USD time code c at frame c at the scene's 24 fps, whatever ``timeCodesPerSecond`` says,
  so our codes are in 1/24 s and the asset plays at its own speed.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import animus3d_io as a3
from animus3d_io.asset import Metadata, SplatAsset
from animus3d_io.formats.usd.geometry import display_colors, widths_from_scales
from animus3d_io.formats.usd.layout import TIME_CODES_PER_SECOND
from animus3d_io.motion import BakedMotion
from animus3d_io.samples import figure_splats
from animus3d_io.transforms import convert_frame

SCRIPT = Path(__file__).resolve().parents[1] / "tools" / "blender" / "check_blender_import.py"
BLENDERS = {
    "4.5": ("ANIMUS3D_BPY_PYTHON", "python3.11 -m venv .venv-bpy && .venv-bpy/bin/pip install bpy==4.5.15"),
    "5.3": (
        "ANIMUS3D_BPY53_PYTHON",
        "/root/.pyenv/versions/3.13.0/bin/python3.13 -m venv .venv-bpy53 && .venv-bpy53/bin/pip install bpy==5.3.1",
    ),
}
"""Blender version → (environment variable naming its Python with ``bpy``, how to make one)."""

FRAMES = 8
N = 232
POSITION_TOL = 1e-5
"""World positions: Blender evaluates in float32 (USD's Y-up → Z-up rotation matrix is not exact)."""
COVARIANCE_TOL = 1e-5
"""Splat covariances R·diag(σ²)·Rᵀ in the world, relative to the largest entry (float32 rotations)."""
COLOR_8BIT_TOL = 1.0 / 255 + 2e-3
"""glTF COLOR_0 is 8-bit; Blender stores it as a byte colour (sRGB-encoded), re-rounding once more."""
FPS = (24.0, 10.0)
"""24: time codes are the frame indices; 10: frame k at code 2.4·k, between Blender frames."""

FILES = {
    "fig.usda": {},
    "fig.usdc": {},
    "fig.usdz": {},
    "fig_zup.usdc": {"up_axis": "Z"},
    "fig_nofallback.usda": {"fallback": False},
    "fig_proxy.usda": {"fallback_purpose": "proxy"},
    "fig_guide.usda": {"fallback_purpose": "guide"},
    "fig_render.usda": {"fallback_purpose": "render"},
    "fig_default.glb": {},
    "fig_flipbook.glb": {"animation": "flipbook"},
    "fig_morph.glb": {"animation": "morph"},
    "fig_morph_embedded.gltf": {"animation": "morph", "buffer": "embedded"},
}
USD_FILES = ["fig.usda", "fig.usdc", "fig.usdz", "fig_zup.usdc"]
FLIPBOOK_FILES = ["fig_default.glb", "fig_flipbook.glb"]
MORPH_FILES = ["fig_morph.glb", "fig_morph_embedded.gltf"]
MORPH_ERROR = "'PointCloud' object has no attribute 'shape_keys'"
"""What io_scene_gltf2 5.3.43 raises on a POINTS primitive with morph targets (set_morph_weights)."""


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


def _python(version: str) -> str:
    variable, install = BLENDERS[version]
    python = os.environ.get(variable)
    if not python:
        pytest.skip(f"{variable} is not set: point it at a Python with Blender {version}'s bpy module ({install})")
    return python


def _run_blender(version: str, folder: Path, fps: float) -> dict[str, dict[str, Any]]:
    python = _python(version)
    asset = _asset(fps)
    for name, options in FILES.items():
        a3.save(asset, folder / name, **options)
    # Blender's world frame: x right, y forward (into the screen), z up = our RFU.
    blender = convert_frame(asset, "RFU")
    baked = blender.baked_motion()
    np.savez(
        folder / "expected.npz",
        times=baked.times,
        positions=np.stack([baked.frame_splats(k, blender.splats).means for k in range(FRAMES)]),
        fps=fps,
        time_codes_per_second=TIME_CODES_PER_SECOND,
        colors=display_colors(asset.splats.sh[:, 0, :], asset.metadata.color_space),
        radii=widths_from_scales(asset.splats.scales) / 2.0,
        opacities=asset.splats.opacities,
        quats=blender.splats.quats,
        scales=blender.splats.scales,
    )
    files = [str(folder / name) for name in FILES]
    cmd = [python, str(SCRIPT), *files, "--expect", str(folder / "expected.npz"), "--render", str(folder / "png")]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    if done.returncode != 0:
        pytest.fail(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
    report = json.loads(done.stdout)
    assert report["blender"].startswith(version), report["blender"]
    return {Path(r["file"]).name: r for r in report["files"]}


@pytest.fixture(scope="module", params=FPS, ids=[f"{f:g}fps" for f in FPS])
def blender45(request, tmp_path_factory) -> tuple[float, dict[str, dict[str, Any]]]:
    fps = request.param
    return fps, _run_blender("4.5", tmp_path_factory.mktemp(f"blender45_{fps:g}"), fps)


@pytest.fixture(scope="module", params=FPS, ids=[f"{f:g}fps" for f in FPS])
def blender53(request, tmp_path_factory) -> tuple[float, dict[str, dict[str, Any]]]:
    fps = request.param
    return fps, _run_blender("5.3", tmp_path_factory.mktemp(f"blender53_{fps:g}"), fps)


def _objects(report: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [o for o in report["objects"] if o["type"] == kind]


def _usd_last_frame(fps: float) -> int:
    """The stage's endTimeCode: the last frame's code (FRAMES − 1)·24/fps, rounded up to a whole frame."""
    return math.ceil((FRAMES - 1) * TIME_CODES_PER_SECOND / fps - 1e-9)


def _check_usd_timing(r: dict[str, Any], fps: float, shown: list[str]) -> None:
    """The asset's speed and frames: frame k at Blender frame times[k]·24, played at 24 fps, the range
    over every frame, and each integer frame in between showing USD's linear interpolation."""
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (0, _usd_last_frame(fps))
    assert r["scene"]["fps"] == 24.0
    cmp = r["comparison"]
    assert cmp["playback_speed"] == pytest.approx(1.0)  # Blender plays 24 frames = 24 codes = 1 s
    np.testing.assert_allclose(
        [f["blender_frame"] for f in cmp["frames"]], np.arange(FRAMES) * TIME_CODES_PER_SECOND / fps, rtol=0, atol=1e-9
    )
    assert all(f["displayed"] == shown and f["count"] == N for f in cmp["frames"])
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    blender = convert_frame(_asset(fps), "RFU")
    baked = blender.baked_motion()
    for s in r["sampled_frames"]:
        want = baked.sample(s["blender_frame"] / TIME_CODES_PER_SECOND, blender.splats).means.mean(axis=0)
        np.testing.assert_allclose(s["centroid"], want, rtol=0, atol=POSITION_TOL, err_msg=str(s["blender_frame"]))
    assert r["animates"]


# Blender 4.5 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", USD_FILES)
def test_blender45_reads_the_splat_prim_as_animated_points_at_the_asset_speed(blender45, name: str) -> None:
    fps, by_name = blender45
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None
    assert r["warnings"] == []
    # 4.5 knows no ParticleField: the stage's fallbackPrimTypes make the Splats prim a Points prim,
    # whose points, widths and display primvars come from the (invisible) FallbackPoints it references.
    assert [o["name"] for o in r["objects"]] == ["Splats"]
    (points,) = _objects(r, "POINTCLOUD")
    assert points["points"] == N and points["modifiers"] == ["MESH_SEQUENCE_CACHE"]
    assert points["cache"]["object_path"] == "/figure/Splats"
    assert {"displayColor", "displayOpacity", "radius"} <= set(points["attributes"])
    _check_usd_timing(r, fps, ["Splats"])
    cmp = r["comparison"]
    assert cmp["colors_max_abs_error"] < 1e-6
    assert cmp["radii_max_abs_error"] < 1e-7
    assert cmp["opacities_max_abs_error"] < 1e-7
    assert cmp["covariances_max_rel_error"] is None  # points: no orientation, no anisotropy
    assert r["render"]["covered_fraction"] > 0.0  # a point cloud renders as spheres


@pytest.mark.parametrize("name", ["fig_nofallback.usda", "fig_proxy.usda", "fig_guide.usda"])
def test_blender45_without_a_default_purpose_fallback_imports_no_geometry(blender45, name: str) -> None:
    """No fallback, or one of purpose proxy or guide (which the importer skips unless told): only an Empty."""
    _, by_name = blender45
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [(o["name"], o["type"]) for o in r["objects"]] == [("figure", "EMPTY")]
    assert r["comparison"]["max_abs_error"] is None
    assert all(f["count"] == 0 for f in r["comparison"]["frames"])


def test_blender45_imports_a_render_purpose_fallback(blender45) -> None:
    """``fallback_purpose="render"`` writes a visible Points prim beside the splats, which 4.5 plays."""
    fps, by_name = blender45
    r = by_name["fig_render.usda"]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [o["name"] for o in r["objects"]] == ["FallbackPoints"]
    _check_usd_timing(r, fps, ["FallbackPoints"])


@pytest.mark.parametrize("name", MORPH_FILES)
def test_blender45_gltf_morph_targets_become_animated_shape_keys(blender45, name: str) -> None:
    fps, by_name = blender45
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None and r["warnings"] == []
    (mesh,) = _objects(r, "MESH")
    assert (mesh["points"], mesh["edges"], mesh["faces"]) == (N, 0, 0)  # loose vertices only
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


@pytest.mark.parametrize("name", FLIPBOOK_FILES)
def test_blender45_gltf_flipbook_shows_one_frame_node_at_a_time(blender45, name: str) -> None:
    """The default glb (a flipbook) imports and plays in 4.5 too."""
    _, by_name = blender45
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None and r["warnings"] == []
    meshes = _objects(r, "MESH")
    assert [m["name"] for m in meshes] == [f"frame_{k:04d}" for k in range(FRAMES)]
    assert all(m["parent"] == "figure" and m["points"] == N for m in meshes)
    for m in meshes:
        assert {c["data_path"] for c in m["object_animation"]} == {"scale"}
        assert {i for c in m["object_animation"] for i in c["interpolation"]} == {"CONSTANT"}
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 250)
    cmp = r["comparison"]
    assert cmp["playback_speed"] == 1.0
    assert [f["displayed"] for f in cmp["frames"]] == [[f"frame_{k:04d}"] for k in range(FRAMES)]
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    assert cmp["colors_max_abs_error"] < COLOR_8BIT_TOL
    # Between keys the previous frame stays on (STEP), never two at once.
    assert all(len(s["displayed"]) == 1 for s in r["sampled_frames"])
    assert r["animates"]


# Blender 5.3 ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", USD_FILES)
def test_blender53_shows_the_splats_once_at_the_asset_speed(blender53, name: str) -> None:
    fps, by_name = blender53
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None
    assert r["warnings"] == []
    # One object: the splats (the root Xform merged into it). The FallbackPoints prim is invisible,
    # so 5.3 does not import it as a second point cloud drawn on top of the splats.
    assert [o["name"] for o in r["objects"]] == ["Splats"]
    (splats,) = _objects(r, "POINTCLOUD")
    assert splats["pointcloud_type"] == "GAUSSIAN_SPLAT"
    assert splats["points"] == N and splats["modifiers"] == ["MESH_SEQUENCE_CACHE"]
    assert splats["cache"]["object_path"] == "/figure/Splats"
    assert {"position", "rotation", "scale", "radiance:base"} <= set(splats["attributes"])
    _check_usd_timing(r, fps, ["Splats"])
    cmp = r["comparison"]
    assert cmp["covariances_max_rel_error"] < COVARIANCE_TOL  # orientations and σ as in the asset
    assert cmp["opacities_max_abs_error"] < 1e-7
    assert r["render"]["covered_fraction"] > 0.0  # Cycles renders the splats


def test_blender53_without_fallback_imports_the_same_splats(blender53) -> None:
    fps, by_name = blender53
    r = by_name["fig_nofallback.usda"]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [(o["name"], o["type"], o["pointcloud_type"]) for o in r["objects"]] == [
        ("Splats", "POINTCLOUD", "GAUSSIAN_SPLAT")
    ]
    _check_usd_timing(r, fps, ["Splats"])


@pytest.mark.parametrize("name", ["fig_proxy.usda", "fig_guide.usda"])
def test_blender53_skips_a_proxy_or_guide_purpose_fallback(blender53, name: str) -> None:
    """``fallback_purpose="proxy"``/``"guide"`` write a visible Points prim that importers skip by default."""
    fps, by_name = blender53
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [(o["name"], o["pointcloud_type"]) for o in r["objects"]] == [("Splats", "GAUSSIAN_SPLAT")]
    _check_usd_timing(r, fps, ["Splats"])


def test_blender53_shows_a_render_purpose_fallback_on_top_of_the_splats(blender53) -> None:
    """Only the default purpose hides the fallback from 5.3: a render-purpose one is imported too."""
    _, by_name = blender53
    r = by_name["fig_render.usda"]
    assert r["result"] == ["FINISHED"] and r["warnings"] == []
    assert [(o["name"], o["pointcloud_type"]) for o in _objects(r, "POINTCLOUD")] == [
        ("FallbackPoints", "POINTS"),
        ("Splats", "GAUSSIAN_SPLAT"),
    ]
    assert all(f["displayed"] == ["FallbackPoints", "Splats"] for f in r["comparison"]["frames"])


@pytest.mark.parametrize("name", FLIPBOOK_FILES)
def test_blender53_default_glb_imports_as_one_splat_object_per_frame(blender53, name: str) -> None:
    _, by_name = blender53
    r = by_name[name]
    assert r["result"] == ["FINISHED"] and r["error"] is None and r["warnings"] == []
    clouds = _objects(r, "POINTCLOUD")
    assert [c["name"] for c in clouds] == [f"frame_{k:04d}" for k in range(FRAMES)]
    assert all(
        c["pointcloud_type"] == "GAUSSIAN_SPLAT" and c["parent"] == "figure" and c["points"] == N for c in clouds
    )
    for c in clouds:
        assert {a["data_path"] for a in c["object_animation"]} == {"scale"}
        assert {i for a in c["object_animation"] for i in a["interpolation"]} == {"CONSTANT"}
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 250)  # the importer sets no range
    cmp = r["comparison"]
    assert cmp["playback_speed"] == 1.0  # glTF seconds × the scene's fps
    assert [f["displayed"] for f in cmp["frames"]] == [[f"frame_{k:04d}"] for k in range(FRAMES)]
    assert cmp["max_abs_error"] < POSITION_TOL, cmp["frames"]
    assert cmp["covariances_max_rel_error"] < COVARIANCE_TOL
    assert cmp["opacities_max_abs_error"] < 1e-7
    assert cmp["colors_max_abs_error"] < COLOR_8BIT_TOL  # COLOR_0, kept as a byte colour attribute
    assert all(len(s["displayed"]) == 1 for s in r["sampled_frames"])
    assert r["animates"]
    assert r["render"]["covered_fraction"] > 0.0


@pytest.mark.parametrize("name", MORPH_FILES)
def test_blender53_cannot_import_morph_targets_on_splats(blender53, name: str) -> None:
    """A known bug of io_scene_gltf2 5.3.43, not ours: it makes a splat point cloud and then sets
    shape-key weights on it. If this starts passing the import, update docs/blender.md."""
    _, by_name = blender53
    r = by_name[name]
    assert r["result"] == ["CANCELLED"] and MORPH_ERROR in r["error"]
    assert [(o["name"], o["pointcloud_type"]) for o in _objects(r, "POINTCLOUD")] == [("figure", "GAUSSIAN_SPLAT")]
    assert not r["animates"]


# PLY (both versions) ----------------------------------------------------------------------------

PLY_FRAME = "frame_0002.ply"
"""The PLY-sequence frame file imported on its own (the figure moved and turned from the canonical)."""
PLY_SPLAT_ATTRIBUTES = ["position", "radiance:base", *[f"radiance:sh_{i}" for i in range(3)], "rotation", "scale"]
"""What 5.3's PLY importer makes of a 3DGS PLY with SH degree 1: (f_dc, sigmoid(opacity)), the
three degree-1 SH coefficients, the quaternion and exp(scale) — nothing of the raw properties."""


def _ply_columns(path: Path) -> dict[str, np.ndarray]:
    """The properties of a binary little-endian PLY of float vertices only, read straight from the
    file (no reader of ours): name → ``[N]`` float64."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    assert "format binary_little_endian 1.0" in header
    names = [line.split()[2] for line in header if line.startswith("property ")]
    assert all(line.split()[1] == "float" for line in header if line.startswith("property "))
    values = np.frombuffer(data[end:], "<f4").reshape(-1, len(names)).astype(np.float64)
    return {name: values[:, i] for i, name in enumerate(names)}


def _ply_expected(path: Path, out: Path) -> Path:
    """``--expect`` for a static PLY: the file's own x, y, z as Blender world positions at time 0 (an
    identity placement), its normalised quaternions (rot_0 = w), exp(scale) and sigmoid(opacity)."""
    c = _ply_columns(path)
    quats = np.stack([c[f"rot_{i}"] for i in range(4)], axis=1)
    np.savez(
        out,
        times=np.zeros(1),
        positions=np.stack([c["x"], c["y"], c["z"]], axis=1)[None],
        fps=24.0,
        opacities=1.0 / (1.0 + np.exp(-c["opacity"])),
        quats=quats / np.linalg.norm(quats, axis=1, keepdims=True),
        scales=np.exp(np.stack([c[f"scale_{i}"] for i in range(3)], axis=1)),
    )
    return out


def _run_blender_ply(version: str, folder: Path) -> dict[str, dict[str, Any]]:
    """Our default PLY, one frame file of our PLY sequence, and the sequence folder (all its PLYs
    selected at once), each imported with the PLY importer's defaults and sampled over frames 0..7."""
    python = _python(version)
    asset = _asset(24.0)
    a3.save(asset.replace(motion=None), folder / "fig.ply")
    a3.save(asset, folder / "seq")
    runs = [
        (folder / "fig.ply", ["--expect", str(_ply_expected(folder / "fig.ply", folder / "fig.npz"))]),
        (folder / "seq" / PLY_FRAME, ["--expect", str(_ply_expected(folder / "seq" / PLY_FRAME, folder / "f2.npz"))]),
        (folder / "seq", []),
    ]
    reports = {}
    for path, extra in runs:
        cmd = [python, str(SCRIPT), str(path), f"--frames=0:{FRAMES - 1}", *extra, "--render", str(folder / "png")]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
        if done.returncode != 0:
            pytest.fail(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
        report = json.loads(done.stdout)
        assert report["blender"].startswith(version), report["blender"]
        (r,) = report["files"]
        reports["seq/" if path.is_dir() else path.name] = r
    return reports


@pytest.fixture(scope="module")
def ply45(tmp_path_factory) -> dict[str, dict[str, Any]]:
    return _run_blender_ply("4.5", tmp_path_factory.mktemp("blender45_ply"))


@pytest.fixture(scope="module")
def ply53(tmp_path_factory) -> dict[str, dict[str, Any]]:
    return _run_blender_ply("5.3", tmp_path_factory.mktemp("blender53_ply"))


PLY_OBJECT = {"4.5": ("MESH", None), "5.3": ("POINTCLOUD", "GAUSSIAN_SPLAT")}
"""Blender version → (object type, point-cloud type) its PLY importer makes of our PLY."""


def _check_static_ply(r: dict[str, Any], version: str, name: str) -> dict[str, Any]:
    """One object, N points at exactly the file's x, y, z (no axis conversion), nothing animated."""
    assert r["importer"] == "ply" and r["result"] == ["FINISHED"] and r["error"] is None
    assert r["warnings"] == []
    (obj,) = r["objects"]
    kind, cloud = PLY_OBJECT[version]
    assert (obj["name"], obj["type"], obj.get("pointcloud_type")) == (name, kind, cloud)
    assert obj["points"] == N and obj["parent"] is None and obj["modifiers"] == []
    assert obj["object_animation"] == [] and "shape_keys" not in obj
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 250)  # the importer sets no range
    cmp = r["comparison"]
    assert cmp["frames"][0]["displayed"] == [name] and cmp["frames"][0]["count"] == N
    assert cmp["max_abs_error"] == 0.0  # world position = the file's (x, y, z), bit for bit
    assert all(s["displayed"] == [name] for s in r["sampled_frames"])
    assert not r["animates"]
    if version == "4.5":
        # Loose vertices; every PLY property kept as a plain float attribute, uninterpreted.
        assert (obj["edges"], obj["faces"]) == (0, 0)
        raw = ["opacity", *[f"f_dc_{i}" for i in range(3)], *[f"f_rest_{i}" for i in range(9)]]
        raw += [f"scale_{i}" for i in range(3)] + [f"rot_{i}" for i in range(4)]
        assert sorted(obj["attributes"]) == sorted(["position", "normal", *raw])
        assert cmp["opacities_max_abs_error"] is None and cmp["covariances_max_rel_error"] is None
        assert r["render"]["covered_fraction"] == 0.0  # loose vertices do not render
    else:
        assert obj["attributes"] == PLY_SPLAT_ATTRIBUTES
        assert cmp["covariances_max_rel_error"] < COVARIANCE_TOL  # rotation and exp(scale) as in the file
        assert cmp["opacities_max_abs_error"] < 1e-7  # radiance:base α = sigmoid(opacity)
        assert r["render"]["covered_fraction"] > 0.0  # Cycles renders the splats
    return obj


@pytest.mark.parametrize("version", ["4.5", "5.3"])
def test_blender_imports_our_ply_as_static_points_at_the_files_coordinates(request, version: str) -> None:
    """4.5: a Mesh of loose vertices with the raw properties; 5.3: a GAUSSIAN_SPLAT point cloud.
    Both place the file's numbers unchanged in Blender's Z-up world (RDF data lies on its side)."""
    r = request.getfixturevalue("ply" + version.replace(".", ""))["fig.ply"]
    _check_static_ply(r, version, "fig")


@pytest.mark.parametrize("version", ["4.5", "5.3"])
def test_blender_imports_a_ply_sequence_frame_as_a_static_object(request, version: str) -> None:
    reports = request.getfixturevalue("ply" + version.replace(".", ""))
    r = reports[PLY_FRAME]
    _check_static_ply(r, version, PLY_FRAME.removesuffix(".ply"))
    # The frame's own positions, not the canonical's: the figure moved.
    moved = np.subtract(r["sampled_frames"][0]["centroid"], reports["fig.ply"]["sampled_frames"][0]["centroid"])
    assert np.linalg.norm(moved) > 0.1


@pytest.mark.parametrize("version", ["4.5", "5.3"])
def test_blender_does_not_play_a_ply_sequence_folder(request, version: str) -> None:
    """All the folder's PLYs imported at once: one static object per file (the canonical too), all
    shown at every frame; sequence.json means nothing to Blender."""
    r = request.getfixturevalue("ply" + version.replace(".", ""))["seq/"]
    assert r["result"] == ["FINISHED"] and r["error"] is None and r["warnings"] == []
    names = ["canonical", *[f"frame_{k:04d}" for k in range(FRAMES)]]
    kind, cloud = PLY_OBJECT[version]
    assert [(o["name"], o["type"], o.get("pointcloud_type")) for o in r["objects"]] == [(n, kind, cloud) for n in names]
    assert all(o["points"] == N and o["object_animation"] == [] and o["modifiers"] == [] for o in r["objects"])
    assert (r["scene"]["frame_start"], r["scene"]["frame_end"]) == (1, 250)
    assert [s["blender_frame"] for s in r["sampled_frames"]] == list(range(FRAMES))
    assert all(s["displayed"] == names and s["count"] == len(names) * N for s in r["sampled_frames"])
    assert not r["animates"]
