"""No file is ever unpickled: checked by parsing every module of ``animus3d_io`` and ``animus3d_train``.

A pickle runs code when it is loaded, so a hostile "asset", "field" or "checkpoint" could run anything. Files
are read with safetensors, JSON, plyfile, pxr and our own parsers only. The one use of :mod:`pickle` is
:mod:`animus3d_io.isolation`, which moves a result from our own child process to its parent (bytes that
process made itself, never a file's); it is listed here, and any other use fails the test with its line.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("animus3d_io", "animus3d_train")
PICKLERS = {"pickle", "cPickle", "_pickle", "dill", "cloudpickle", "joblib", "shelve", "marshal"}
ALLOWED = {"animus3d_io/isolation.py": {"pickle"}}
"""Module -> the pickling modules it may import (results between our own processes, never a file)."""
LOADERS = {("torch", "load"), ("np", "load"), ("numpy", "load"), ("pd", "read_pickle"), ("pandas", "read_pickle")}
"""``module.function`` calls that unpickle (``numpy.load`` does with ``allow_pickle``; ``torch.load`` by default)."""


def _breaches(path: Path) -> list[str]:
    rel = path.relative_to(REPO).as_posix()
    allowed = ALLOWED.get(rel, set())
    out = []
    for node in ast.walk(ast.parse(path.read_text(), filename=rel)):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name.split(".")[0] for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module.split(".")[0]]
        for name in names:
            if name in PICKLERS and name not in allowed:
                out.append(f"{rel}:{node.lineno}: imports {name}")
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            if isinstance(owner, ast.Name) and (owner.id, node.func.attr) in LOADERS:
                out.append(f"{rel}:{node.lineno}: calls {owner.id}.{node.func.attr}")
    return out


def test_no_module_unpickles_a_file() -> None:
    found = [b for pkg in PACKAGES for path in sorted((REPO / pkg).rglob("*.py")) for b in _breaches(path)]
    assert found == [], "unpickling (a file could run code when read):\n" + "\n".join(found)


def test_the_checker_sees_a_pickle(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(f"{__name__}.REPO", tmp_path)
    bad = tmp_path / "animus3d_io" / "bad.py"
    bad.parent.mkdir()
    bad.write_text("import pickle\nimport torch\nx = torch.load('a.pt')\n")
    assert _breaches(bad) == ["animus3d_io/bad.py:1: imports pickle", "animus3d_io/bad.py:3: calls torch.load"]
