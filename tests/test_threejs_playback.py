"""Independent playback check: three.js's GLTFLoader + AnimationMixer play our GLB in Node.

``tools/node/three_playback.mjs`` loads the file with three (pinned in tools/node/package.json),
plays the first clip at given times and computes every visible point's world position the way
three's vertex shader applies morph targets. The positions must equal the asset's own
(``BakedMotion.frame`` at keys; for morph files the linear blend, which is ``BakedMotion.sample``
for positions, between keys; for flipbooks the held frame) in glTF's frame, RUB.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import animus3d_io
from animus3d_io import BakedMotion, CoordinateFrame, Metadata, SplatAsset, Splats
from animus3d_io.quaternions import matrix_to_quat, quat_multiply
from tests.strategies import unit_quats

ROOT = Path(__file__).resolve().parents[1]
NODE_DIR = ROOT / "tools" / "node"
SCRIPT = NODE_DIR / "three_playback.mjs"
N, T, FPS = 50, 5, 24.0

pytestmark = [
    pytest.mark.node,
    pytest.mark.skipif(
        not (NODE_DIR / "node_modules" / "three").is_dir() or shutil.which("node") is None,
        reason="tools/node/node_modules/three is absent (npm ci --prefix tools/node) or node missing",
    ),
]


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def moving_asset(frame: str) -> SplatAsset:
    """50 splats turning about a tilted axis while translating; scales and opacities change too."""
    rng = np.random.default_rng(7)
    means = rng.normal(size=(N, 3))
    quats = unit_quats(rng.normal(size=(N, 4))).astype(np.float64)
    splats = Splats(
        means=means,
        quats=quats,
        scales=rng.uniform(0.01, 0.2, (N, 3)),
        opacities=rng.uniform(0.2, 1, N),
        sh=rng.normal(size=(N, 4, 3)) * 0.3,
    )
    offsets, fquats = [], []
    for k in range(T):
        r = _rotation(np.array([0.3, 1.0, 0.2]), 0.25 * k)
        offsets.append(means @ r.T + np.array([0.2, -0.1, 0.05]) * k - means)
        fquats.append(quat_multiply(np.broadcast_to(matrix_to_quat(r), (N, 4)), quats))
    motion = BakedMotion(
        times=np.arange(T) / FPS,
        offsets=np.stack(offsets),
        quats=np.stack(fquats),
        scales=splats.scales[None] * np.linspace(1, 1.5, T)[:, None, None],
        opacities=np.clip(splats.opacities[None] * np.linspace(1, 0.8, T)[:, None], 0, 1),
    )
    return SplatAsset(splats, motion, Metadata(name="mover", fps=FPS, frame=CoordinateFrame(frame)))


def three_play(
    path: Path, times: list[float], expect: np.ndarray | None = None, plugin: bool = False
) -> tuple[dict, np.ndarray]:
    out = path.with_suffix(".positions.f32")
    cmd = ["node", str(SCRIPT), str(path), "--times", ",".join(repr(t) for t in times), "--out", str(out)]
    if expect is not None:
        exp = path.with_suffix(".expected.f32")
        expect.astype("<f4").tofile(exp)
        cmd += ["--expect", str(exp)]
    if plugin:
        cmd.append("--splat-plugin")
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    return report, np.fromfile(out, "<f4").reshape(len(times), -1, 3)


def sample_times() -> tuple[list[float], list[float]]:
    """The exact frame times k/fps (the writer rounds float32 keys down, so a STEP key is never late), and
    mid-frame times."""
    keys = [k / FPS for k in range(T)]
    mids = [(k + 0.5) / FPS for k in range(T - 1)]
    return keys, mids


def expected_positions(asset: SplatAsset, times: list[float], hold: bool) -> np.ndarray:
    """``[S, N, 3]`` means at ``times`` in RUB: blended (morph) or the held earlier frame (flipbook STEP)."""
    m = asset.motion
    to_rub = asset.metadata.frame.matrix_to(CoordinateFrame("RUB"))
    rows = []
    for t in times:
        if hold:
            k = int(np.searchsorted(m.times, t, side="right")) - 1
            means = m.frame_splats(k, asset.splats).means
        else:
            means = m.sample(t, asset.splats).means
        rows.append(np.asarray(means, np.float64) @ to_rub.T)
    return np.stack(rows)


def check_points_primitive(obj: dict) -> None:
    assert obj["type"] == "Points" and obj["isPoints"] and not obj["isMesh"]
    color = obj["attributes"]["color"]
    assert (color["itemSize"], color["normalized"], color["array"], color["count"]) == (4, True, "Uint8Array", N)
    assert obj["material"]["type"] == "PointsMaterial" and obj["material"]["vertexColors"] is True
    assert obj["count"] == N


@pytest.mark.parametrize("frame", ["RUB", "RDF"])
def test_three_plays_morph_targets_as_moving_points(tmp_path: Path, frame: str) -> None:
    asset = moving_asset(frame)
    path = tmp_path / "m.glb"
    animus3d_io.save(asset, path, animation="morph")
    keys, mids = sample_times()
    times = keys + mids
    want = expected_positions(asset, times, hold=False)
    report, got = three_play(path, times, expect=want)

    assert report["objects"].get("Mesh", 0) == 0 and report["objects"]["Points"] == 1
    (obj,) = report["renderables"]
    check_points_primitive(obj)
    # three keeps only POSITION morphs (it knows POSITION/NORMAL/COLOR_0); our ROTATION/SCALE/OPACITY
    # deltas are not loaded at all, and the KHR attributes are plain lower-cased custom attributes.
    assert obj["morphAttributes"] == {"position": T} and obj["morphTargetsRelative"] is True
    assert obj["morphTargetInfluences"] == T
    assert "khr_gaussian_splatting:rotation" in obj["attributes"]
    (clip,) = report["clips"]
    (track,) = clip["tracks"]
    assert track["name"].endswith(".morphTargetInfluences") and track["interpolation"] == "LINEAR"
    assert (track["keys"], track["valueSize"]) == (T, T)
    assert report["warnings"] == []

    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    for s in report["samples"]:
        assert s["maxAbsDiff"] <= 1e-5
        assert s["maxDiffVsThreeGetVertexPosition"] <= 1e-6  # three's own CPU morph agrees
        assert s["pointsOutsideBoundingSphere"] == 0  # the loader's bounds include the morphs: no false culling
    for k, s in enumerate(report["samples"][:T]):
        assert s["influences"]["mover"] == pytest.approx(np.eye(T)[k].tolist(), abs=1e-6)


@pytest.mark.parametrize("frame", ["RUB", "RDF"])
def test_three_plays_flipbook_one_visible_frame(tmp_path: Path, frame: str) -> None:
    asset = moving_asset(frame)
    path = tmp_path / "f.glb"
    animus3d_io.save(asset, path, animation="flipbook")
    keys, mids = sample_times()
    times = keys + mids
    want = expected_positions(asset, times, hold=True)
    report, got = three_play(path, times)

    assert report["objects"].get("Mesh", 0) == 0 and report["objects"]["Points"] == T
    for obj in report["renderables"]:
        check_points_primitive(obj)
        assert obj["morphAttributes"] == {}
    (clip,) = report["clips"]
    assert len(clip["tracks"]) == T
    assert all(t["name"].endswith(".scale") and t["interpolation"] == "DISCRETE" for t in clip["tracks"])

    shown = [s["visible"] for s in report["samples"]]
    assert shown == [[f"frame_{k:04d}"] for k in range(T)] + [[f"frame_{k:04d}"] for k in range(T - 1)]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    # The hidden frames are scaled to 0, not removed: three still draws their points, all on one spot
    # (the root's origin). Recorded here so a change in three (or in our writer) is noticed.
    assert all(s["hiddenPoints"] == N * (T - 1) and s["hiddenDistinctPositions"] == 1 for s in report["samples"])


def test_three_gaussian_splat_plugin_drops_morph_animation(tmp_path: Path) -> None:
    """three's own KHR_gaussian_splatting plugin builds a GaussianSplat with no morph targets: the
    weights track is dropped and the canonical splats stay still; the flipbook still plays."""
    asset = moving_asset("RUB")
    keys, _ = sample_times()
    morph, flip = tmp_path / "m.glb", tmp_path / "f.glb"
    animus3d_io.save(asset, morph, animation="morph")
    animus3d_io.save(asset, flip)  # the default

    report, got = three_play(morph, keys, plugin=True)
    assert report["objects"] == {"Group": 1, "GaussianSplat": 1}
    assert report["clips"][0]["tracks"] == []
    np.testing.assert_allclose(got, np.broadcast_to(asset.splats.means, got.shape), rtol=0, atol=1e-6)

    report, got = three_play(flip, keys, plugin=True)
    assert report["objects"]["GaussianSplat"] == T
    np.testing.assert_allclose(got, expected_positions(asset, keys, hold=True), rtol=0, atol=1e-5)
