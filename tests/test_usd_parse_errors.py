"""USD refusals say where (issue 12): OpenUSD's own located diagnostic, not its generic "Failed to open
layer", with the usda line and column and no C++ internal namespaces."""

from __future__ import annotations

from pathlib import Path

import pytest

import animus3d_io
from animus3d_io.errors import FormatError

pytest.importorskip("pxr")
pytest.importorskip("animus3d_io.formats.usd")

CASES = [
    (
        "unclosed-tuple",
        '#usda 1.0\n(\n)\ndef Points "x" {\n  float3[] points = [(1,2,3), (1,2]\n}\n',
        r"h\.usda: USD cannot open the file \(line 5, column 35: parse error matching "
        r"Sdf_TextFileFormatParser::TupleValueClose at '\]' in </x\.points>\)",
    ),
    (
        "unclosed-list",
        '#usda 1.0\ndef Points "x" {\n  float3[] points = [(1,2,3)\n  int q = "s"\n}\n',
        r"h\.usda: USD cannot open the file \(line 4, column 3: parse error matching "
        r"Sdf_TextFileFormatParser::ListValueClose at 'int q = \"s\"' in </x\.points>\)",
    ),
]


@pytest.mark.parametrize(("text", "match"), [(t, m) for _, t, m in CASES], ids=[c[0] for c in CASES])
def test_a_usda_parse_error_names_line_and_column(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "h.usda"
    path.write_text(text)
    with pytest.raises(FormatError, match=match) as info:
        animus3d_io.load(path)
    message = str(info.value)
    assert "pxrInternal" not in message and "Failed to open layer" not in message and ".cpp" not in message


def test_the_detail_falls_back_to_the_last_line_when_usd_says_nothing_specific() -> None:
    from animus3d_io.formats.usd.reader import parse_detail

    text = "\n\tError in 'X::Open' at line 12 in file a.cpp : 'Failed to open layer @/a.usda@'"
    assert (
        parse_detail(text, Path("/a.usda"))
        == "Error in 'X::Open' at line 12 in file a.cpp : 'Failed to open layer @/a.usda@'"
    )
