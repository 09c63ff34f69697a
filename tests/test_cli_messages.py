"""What a newcomer sees from the command line (issue 11): warnings in one line of our own format
(the source line and category only with ``--debug``), and outputs that never record the user's
local folders."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import blake3
import numpy as np
import pytest
from plyfile import PlyData, PlyElement

import animus3d_io

NAMES = ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2",
         "rot_0", "rot_1", "rot_2", "rot_3"]  # fmt: skip


def _ply_with_infinite_opacity(path: Path) -> Path:
    """A splat-transform-like PLY (written by plyfile) with one +inf opacity logit: read with a warning."""
    rows = np.zeros(3, [(name, "f4") for name in NAMES])
    rows["x"] = [0.0, 1.0, 2.0]
    rows["rot_0"] = 1.0
    rows["scale_0"] = rows["scale_1"] = rows["scale_2"] = -2.0
    rows["opacity"] = [0.5, np.inf, -1.0]
    PlyData([PlyElement.describe(rows, "vertex")]).write(str(path))
    return path


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "animus3d_io", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_a_warning_is_one_line_of_our_format(tmp_path: Path) -> None:
    _ply_with_infinite_opacity(tmp_path / "inf.ply")
    done = _cli("convert", "inf.ply", "out.usda", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    warning_lines = [line for line in lines if "warning" in line.lower()]
    assert len(warning_lines) == 1, done.stderr
    assert warning_lines[0].startswith("animus3d convert: warning: inf.ply: element 'vertex': row 1: ")
    assert "+inf in 1 row" in warning_lines[0]
    assert "UserWarning" not in done.stderr and ".py:" not in done.stderr  # no category, no source line


def test_debug_shows_python_s_own_warning_display(tmp_path: Path) -> None:
    _ply_with_infinite_opacity(tmp_path / "inf.ply")
    done = _cli("--debug", "convert", "inf.ply", "out.usda", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "UserWarning" in done.stderr and ".py:" in done.stderr


def test_main_restores_the_caller_s_warning_display(tmp_path: Path) -> None:
    import warnings

    from animus3d_io.cli.main import main

    _ply_with_infinite_opacity(tmp_path / "inf.ply")
    before = warnings.showwarning
    assert main(["info", str(tmp_path / "inf.ply")]) == 0
    assert warnings.showwarning is before


@pytest.mark.parametrize("suffix", [".usda", ".glb", ".ply"])
def test_outputs_record_the_input_s_name_and_hash_not_its_folder(tmp_path: Path, suffix: str) -> None:
    folder = tmp_path / "private-user-folder"
    folder.mkdir()
    source = _ply_with_infinite_opacity(folder / "inf.ply")
    out = tmp_path / f"out{suffix}"
    done = _cli("convert", str(source), str(out), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert b"private-user-folder" not in out.read_bytes()
    provenance = animus3d_io.load(out).metadata.provenance
    if suffix == ".ply":  # a PLY records no provenance of ours: the reader describes the file itself
        assert provenance["source"] == "out.ply"
        assert provenance["source_blake3"] == blake3.blake3(out.read_bytes()).hexdigest()
    else:
        assert provenance["source"] == "inf.ply"
        assert provenance["source_blake3"] == blake3.blake3(source.read_bytes()).hexdigest()


def test_reprs_are_one_short_line() -> None:
    from animus3d_io.field import FieldDrivenMotion
    from animus3d_io.transforms import convert_frame
    from tests.strategies import random_asset
    from tests.test_motion_field import random_field, tiny_config

    baked = random_asset(seed=1, n=500, sh_degree=2, frames=4, name="walk")
    assert repr(baked) == (
        "SplatAsset('walk', N=500, SH degree 2, motion BakedMotion(4 frames, 0..0.125 s, N=500, "
        "animating means, quats, scales, opacities), 24 fps, frame RDF)"
    )
    assert repr(baked.splats) == "Splats(N=500, SH degree 2)"
    static = random_asset(seed=1, n=3, name="")
    assert repr(static) == "SplatAsset(N=3, SH degree 1, static, frame RDF)"
    field = baked.replace(motion=FieldDrivenMotion(random_field(tiny_config())))
    text = repr(convert_frame(field, "RUB"))
    assert text.startswith(
        "SplatAsset('walk', N=500, SH degree 2, motion TransformedMotion(FieldDrivenMotion(MotionField("
    )
    assert text.endswith("seen through a frame change), 24 fps, frame RUB)")
    for asset in (baked, static, field):
        assert "\n" not in repr(asset) and len(repr(asset)) < 300
