"""The format table: detection by magic bytes then suffix, clear errors, and atomic saves."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

import animus3d_io
from animus3d_io import registry
from animus3d_io.errors import MissingDependencyError, UnknownFormatError, ValidationError
from animus3d_io.registry import FormatEntry

FAKE = FormatEntry("fake", "test-only JSON", (".fake",), "tests._fake_format", magic=(b"FAKESPLAT",))
NEEDS_MISSING = FormatEntry(
    "needy", "needs a missing lib", (".needy",), "tests._fake_format", requires=("no_such_library_xyz",), extra="needy"
)


@pytest.fixture
def fake_table(monkeypatch):
    monkeypatch.setattr(registry, "FORMATS", registry.FORMATS + (FAKE, NEEDS_MISSING))


def _asset(n=5):
    s = animus3d_io.Splats.empty(n).replace(means=np.arange(3 * n, dtype=np.float32).reshape(n, 3))
    return animus3d_io.SplatAsset(s)


def test_magic_bytes_win_over_the_suffix(fake_table, tmp_path):
    path = tmp_path / "misnamed.ply"
    animus3d_io.save(_asset(), tmp_path / "a.fake")
    path.write_bytes((tmp_path / "a.fake").read_bytes())
    assert registry.detect_for_reading(path).name == "fake"
    np.testing.assert_array_equal(animus3d_io.load(path).splats.means, _asset().splats.means)


def test_unknown_format_lists_the_known_ones(tmp_path):
    path = tmp_path / "x.xyz"
    path.write_bytes(b"\x00\x01 not a splat file")
    with pytest.raises(UnknownFormatError, match=r"x\.xyz: unrecognised format .*known formats: ply \(\.ply\)"):
        animus3d_io.load(path)
    with pytest.raises(UnknownFormatError, match=r"cannot tell the format from the suffix '\.xyz'.*usd"):
        animus3d_io.save(_asset(), path)
    with pytest.raises(UnknownFormatError, match="unknown format 'bogus'; known formats: ply, ply-sequence"):
        animus3d_io.load(path, format="bogus")


def test_an_unknown_format_is_refused_without_echoing_the_file(tmp_path):
    """A file that failed every magic check may hold anything (a key, a password): none of its bytes are shown."""
    path = tmp_path / "secret.xyz"
    path.write_bytes(b"PASSWORD=hunter2\n")
    with pytest.raises(UnknownFormatError) as caught:
        animus3d_io.load(path)
    message = str(caught.value)
    assert re.search(
        r"secret\.xyz: unrecognised format \(its first bytes match no format's magic, and no format "
        r"reads the suffix '\.xyz'\); known formats: ",
        message,
    ), message
    assert "PASSWORD" not in message and "hunter" not in message and "b'" not in message


def test_empty_and_missing_files(tmp_path):
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    with pytest.raises(UnknownFormatError, match=r"empty\.ply: the file is empty \(0 bytes\)"):
        animus3d_io.load(empty)
    with pytest.raises(FileNotFoundError, match="nope.ply: no such file"):
        animus3d_io.load(tmp_path / "nope.ply")


def test_missing_dependency_names_the_extra(fake_table, tmp_path):
    with pytest.raises(MissingDependencyError, match=r"'no_such_library_xyz'.*pip install 'animus3d\[needy\]'"):
        animus3d_io.save(_asset(), tmp_path / "a.needy")


def test_failed_save_leaves_the_old_file_whole(fake_table, tmp_path):
    target = tmp_path / "keep.fake"
    animus3d_io.save(_asset(3), target)
    before = target.read_bytes()
    with pytest.raises(OSError, match="disk full"):
        animus3d_io.save(_asset(7), target, fail_after_bytes=20)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.fake"]


def test_invalid_asset_is_refused_before_writing(fake_table, tmp_path):
    a = _asset()
    bad = a.replace(splats=a.splats.replace(opacities=np.full(5, 3.0, np.float32)))
    with pytest.raises(ValidationError, match=r"(?s)bad\.fake: 1 problem.*splats\.opacities\[0\]: value 3\.0"):
        animus3d_io.save(bad, tmp_path / "bad.fake")
    assert not any(tmp_path.iterdir())


def test_importing_the_io_package_pulls_in_neither_torch_nor_pxr():
    code = "import animus3d_io, sys; print(sorted(m for m in ('torch', 'pxr', 'pygltflib') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_write_atomically_keeps_the_old_file_when_the_writer_fails(tmp_path):
    from animus3d_io.atomic import write_atomically

    target = tmp_path / "curves.png"
    target.write_bytes(b"old image")

    def half_then_fail(tmp):
        tmp.write_bytes(b"new ima")
        raise OSError("disk full (simulated)")

    with pytest.raises(OSError, match="disk full"):
        write_atomically(target, half_then_fail)
    assert target.read_bytes() == b"old image"
    assert [p.name for p in tmp_path.iterdir()] == ["curves.png"]
    write_atomically(target, lambda tmp: tmp.write_bytes(b"new image"))
    assert target.read_bytes() == b"new image"
