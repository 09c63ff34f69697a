"""House rules about who imports whom, checked by parsing every module's imports with ``ast``.

Each rule lists every breach as ``file:line: module imports target``, so a failure says what to move.
The rules (docs/architecture.md draws them):

1. ``animus3d_io`` imports neither torch, its model libraries, nor ``animus3d_train``.
2. ``animus3d_io.formats`` imports neither the CLI nor the package root (``from animus3d_io import X``,
   ``from ... import X``): the root imports the formats' table, so a format importing the root is a cycle.
3. ``animus3d_train`` reaches formats only through ``animus3d_io.load`` / ``save``.
4. No import cycles among modules, counting the imports that run when a module is imported.

Imports inside functions count for rules 1 to 3 (they run sooner or later). ``if TYPE_CHECKING:`` imports count
for rules 1 to 3 too, but not for cycles: they never run.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("animus3d_io", "animus3d_train")

# Rule 1: top-level modules animus3d_io never imports.
IO_FORBIDDEN = ("torch", "torchvision", "diffusers", "transformers", "peft", "gsplat", "animus3d_train")

# Rule 2's exceptions: (importing module, imported module) -> why. Empty: no format imports the package root.
FORMATS_ROOT_ALLOWED: dict[tuple[str, str], str] = {}

# Rule 3: what animus3d_train must not import: the formats, and the table that names them.
TRAIN_FORBIDDEN = ("animus3d_io.formats", "animus3d_io.registry")

# Rule 3's exceptions: (importing module, imported module) -> why. Empty today: the trainer reads and writes
# files only through animus3d_io.load/save. An entry that no longer matches an import fails the test, so the
# list cannot go stale.
TRAIN_FORMATS_ALLOWED: dict[tuple[str, str], str] = {}


@dataclass(frozen=True)
class Import:
    """One imported module, as one ``import`` or ``from ... import`` statement names it."""

    source: str  # the importing module, e.g. "animus3d_io.formats.ply"
    path: Path
    line: int
    target: str  # the imported module, absolute, e.g. "animus3d_io.errors" or "torch.nn"
    in_function: bool  # inside a def: runs when called, not when the module is imported
    type_checking: bool  # under ``if TYPE_CHECKING:``: never runs

    def where(self, root: Path) -> str:
        try:
            shown = self.path.relative_to(root)
        except ValueError:
            shown = self.path
        return f"{shown}:{self.line}"

    @property
    def at_import_time(self) -> bool:
        return not self.in_function and not self.type_checking


def find_modules(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Module name -> file, for every ``.py`` file of ``packages`` under ``root``."""
    modules: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _ImportVisitor(ast.NodeVisitor):
    def __init__(self, module: str, path: Path, modules: dict[str, Path]) -> None:
        self.module = module
        self.path = path
        self.modules = modules
        self.is_package = path.name == "__init__.py"
        self.function_depth = 0
        self.type_checking_depth = 0
        self.found: list[Import] = []

    def _add(self, node: ast.AST, target: str) -> None:
        target = target.removesuffix(".__init__")
        self.found.append(
            Import(self.module, self.path, node.lineno, target, self.function_depth > 0, self.type_checking_depth > 0)
        )

    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) -> None:
        self.function_depth += 1
        self.generic_visit(node)
        self.function_depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):
            self.type_checking_depth += 1
            for child in node.body:
                self.visit(child)
            self.type_checking_depth -= 1
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(node, alias.name)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            package = self.module.split(".") if self.is_package else self.module.split(".")[:-1]
            if node.level - 1 > len(package) - 1:
                raise ValueError(f"{self.path}:{node.lineno}: relative import goes above the top-level package")
            base_parts = package[: len(package) - (node.level - 1)]
            base = ".".join(base_parts + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        for alias in node.names:
            submodule = f"{base}.{alias.name}"
            # ``from pkg import mod`` imports the module pkg.mod; ``from pkg import name`` runs pkg's __init__.
            self._add(node, submodule if submodule in self.modules else base)


def parse_imports(modules: dict[str, Path]) -> list[Import]:
    """Every import of every module, top-level and function-level alike."""
    found: list[Import] = []
    for module, path in modules.items():
        visitor = _ImportVisitor(module, path, modules)
        visitor.visit(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)))
        found.extend(visitor.found)
    return found


def _in(name: str, prefixes: Iterable[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def io_heavy_imports(imports: Iterable[Import]) -> list[Import]:
    """Rule 1's breaches: animus3d_io importing torch, a model library or animus3d_train."""
    return [i for i in imports if _in(i.source, ["animus3d_io"]) and _in(i.target, IO_FORBIDDEN)]


def formats_upward_imports(imports: Iterable[Import]) -> list[Import]:
    """Rule 2's breaches: animus3d_io.formats importing the CLI or the package root."""
    return [
        i
        for i in imports
        if _in(i.source, ["animus3d_io.formats"]) and (i.target == "animus3d_io" or _in(i.target, ["animus3d_io.cli"]))
    ]


def train_format_imports(imports: Iterable[Import]) -> list[Import]:
    """Rule 3's imports: animus3d_train importing a format module or the format table."""
    return [i for i in imports if _in(i.source, ["animus3d_train"]) and _in(i.target, TRAIN_FORBIDDEN)]


def import_graph(
    imports: Iterable[Import], modules: Iterable[str], *, count_functions: bool
) -> dict[str, list[Import]]:
    """Module -> its imports of other project modules (those that run at import time, or all of them)."""
    known = set(modules)
    graph: dict[str, list[Import]] = {m: [] for m in known}
    for i in imports:
        if i.type_checking or (i.in_function and not count_functions):
            continue
        if i.target in known and i.target != i.source:
            graph[i.source].append(i)
    return graph


def strongly_connected(graph: dict[str, list[Import]]) -> list[list[str]]:
    """The graph's strongly connected components of two or more modules, each sorted (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work: list[tuple[str, Iterator[Import]]] = [(start, iter(graph[start]))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, edges = work[-1]
            advanced = False
            for edge in edges:
                nxt = edge.target
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(graph[nxt])))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    components.append(sorted(component))
    return sorted(components)


def a_cycle(graph: dict[str, list[Import]], component: list[str]) -> list[Import]:
    """One shortest cycle through the component's first module, as the imports that close it."""
    members = set(component)
    start = component[0]
    came_by: dict[str, Import] = {}
    frontier = [start]
    while frontier:
        following: list[str] = []
        for node in frontier:
            for edge in graph[node]:
                if edge.target not in members:
                    continue
                if edge.target == start:
                    path = [edge]
                    while path[0].source != start:
                        path.insert(0, came_by[path[0].source])
                    return path
                if edge.target not in came_by:
                    came_by[edge.target] = edge
                    following.append(edge.target)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")  # a component of 2+ always has one


def describe_cycles(graph: dict[str, list[Import]], root: Path) -> list[str]:
    """One paragraph per cycle: its modules, then each import that closes it, with file:line."""

    def line(edge: Import) -> str:
        kind = " (inside a function)" if edge.in_function else ""
        return f"  {edge.where(root)}: {edge.source} imports {edge.target}{kind}"

    lines = []
    for component in strongly_connected(graph):
        members = set(component)
        cycle = a_cycle(graph, component)
        lines.append(f"cycle among {', '.join(component)}:")
        lines.extend(line(edge) for edge in cycle)
        others = dict.fromkeys(line(e) for m in component for e in graph[m] if e.target in members and e not in cycle)
        if others:
            lines.append("  other imports among these modules:")
            lines.extend("  " + text for text in others)
    return lines


def _report(breaches: Iterable[Import], rule: str, root: Path = ROOT) -> str:
    lines = [f"{i.where(root)}: {i.source} imports {i.target}" for i in breaches]
    return f"{rule}; {len(lines)} import(s) break it:\n" + "\n".join(lines)


# -- the rules, on the project's own modules ---------------------------------------------------------------


@pytest.fixture(scope="module")
def project() -> tuple[dict[str, Path], list[Import]]:
    modules = find_modules(ROOT)
    return modules, parse_imports(modules)


def test_the_parser_sees_both_packages_and_function_level_imports(project):
    modules, imports = project
    assert "animus3d_io" in modules and "animus3d_io.formats.ply" in modules and "animus3d_train.trainer" in modules
    assert any(i.in_function for i in imports), "no function-level import found: the visitor is broken"
    assert any(i.source == "animus3d_io" and i.target == "animus3d_io.api" for i in imports)


def test_io_never_imports_torch_or_the_trainer(project):
    breaches = io_heavy_imports(project[1])
    if breaches:
        pytest.fail(_report(breaches, f"animus3d_io must not import {', '.join(IO_FORBIDDEN)}"))


def test_every_io_module_imports_with_torch_and_the_trainer_blocked(project):
    """Rule 1 at run time: import every animus3d_io module with the forbidden packages made unimportable.

    The numba kernels (``animus3d_io.accel.*_kernel``) are numba source, imported only by ``accel.kernels``
    after it checked that numba is there: without numba (the io-only venv) they are left out.
    """
    numba_missing = importlib.util.find_spec("numba") is None
    modules = sorted(
        m
        for m in project[0]
        if _in(m, ["animus3d_io"])
        and not m.endswith("__main__")
        and not (numba_missing and m.startswith("animus3d_io.accel.") and m.endswith("_kernel"))
    )
    code = (
        "import importlib, sys\n"
        f"sys.modules.update(dict.fromkeys({list(IO_FORBIDDEN)!r}))\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert res.returncode == 0, f"an animus3d_io module needs {', '.join(IO_FORBIDDEN)} to import:\n{res.stderr}"


def test_formats_import_neither_the_cli_nor_the_package_root(project):
    found = formats_upward_imports(project[1])
    breaches = [i for i in found if (i.source, i.target) not in FORMATS_ROOT_ALLOWED]
    if breaches:
        pytest.fail(
            _report(
                breaches,
                "animus3d_io.formats must import neither animus3d_io.cli nor the package root "
                "(import the submodule instead: from ...errors import FormatError)",
            )
        )
    stale = set(FORMATS_ROOT_ALLOWED) - {(i.source, i.target) for i in found}
    assert not stale, f"FORMATS_ROOT_ALLOWED lists imports that no longer exist; remove them: {sorted(stale)}"


def test_trainer_reaches_formats_only_through_load_and_save(project):
    found = train_format_imports(project[1])
    breaches = [i for i in found if (i.source, i.target) not in TRAIN_FORMATS_ALLOWED]
    if breaches:
        pytest.fail(
            _report(
                breaches,
                f"animus3d_train must not import {', '.join(TRAIN_FORBIDDEN)}: use animus3d_io.load / save "
                "(or add an entry with its reason to TRAIN_FORMATS_ALLOWED)",
            )
        )
    stale = set(TRAIN_FORMATS_ALLOWED) - {(i.source, i.target) for i in found}
    assert not stale, f"TRAIN_FORMATS_ALLOWED lists imports that no longer exist; remove them: {sorted(stale)}"


def test_no_import_cycles_at_import_time(project):
    modules, imports = project
    cycles = describe_cycles(import_graph(imports, modules, count_functions=False), ROOT)
    if cycles:
        pytest.fail("import cycles among modules (top-level imports):\n" + "\n".join(cycles))


def test_no_import_cycles_counting_function_level_imports(project):
    """A function-level import hides a cycle until the function runs; it counts here (issue 11 ended the last two:
    asset <-> validate and field.model <-> bake <-> evaluate)."""
    modules, imports = project
    cycles = describe_cycles(import_graph(imports, modules, count_functions=True), ROOT)
    if cycles:
        pytest.fail("import cycles among modules (function-level imports counted):\n" + "\n".join(cycles))


# -- the checker itself, on a made-up package: each rule must catch what it is for ----------------------------


def _fake_tree(tmp_path: Path, files: dict[str, str]) -> tuple[dict[str, Path], list[Import]]:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    modules = find_modules(tmp_path)
    return modules, parse_imports(modules)


FAKE = {
    "animus3d_io/__init__.py": "from .api import load\n",
    "animus3d_io/api.py": "def load():\n    from .formats import ply\n",
    "animus3d_io/errors.py": "",
    "animus3d_io/cli/__init__.py": "",
    "animus3d_io/formats/__init__.py": "",
    "animus3d_io/formats/gltf/__init__.py": "",
    "animus3d_io/formats/gltf/reader.py": (
        "from ... import errors\n"  # a submodule: fine
        "from ...errors import FormatError\n"  # fine
        "from ... import SplatAsset\n"  # line 3: the root
        "def f():\n"
        "    from animus3d_io.cli import main\n"  # line 5: the CLI, inside a function
    ),
    "animus3d_io/formats/ply.py": (
        "import animus3d_io\n"  # line 1: the root
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    import torch\n"  # line 4: never runs, still breaks rule 1
    ),
    "animus3d_io/a.py": "from . import b\n",
    "animus3d_io/b.py": "from .a import x\ndef g():\n    import animus3d_train.trainer\n",
    "animus3d_io/c.py": "def h():\n    from .d import y\n",
    "animus3d_io/d.py": "from animus3d_io import c\n",
    "animus3d_train/__init__.py": "",
    "animus3d_train/trainer.py": "import animus3d_io\nfrom animus3d_io.formats.gltf import reader\n",
}


def test_checker_catches_each_rule_with_its_line(tmp_path):
    modules, imports = _fake_tree(tmp_path, FAKE)
    where = lambda found: sorted(f"{i.where(tmp_path)} {i.target}" for i in found)
    assert where(io_heavy_imports(imports)) == [
        "animus3d_io/b.py:3 animus3d_train.trainer",
        "animus3d_io/formats/ply.py:4 torch",
    ]
    assert where(formats_upward_imports(imports)) == [
        "animus3d_io/formats/gltf/reader.py:3 animus3d_io",
        "animus3d_io/formats/gltf/reader.py:5 animus3d_io.cli",
        "animus3d_io/formats/ply.py:1 animus3d_io",
    ]
    assert where(train_format_imports(imports)) == ["animus3d_train/trainer.py:2 animus3d_io.formats.gltf.reader"]


def test_checker_finds_cycles_and_tells_hidden_ones_apart(tmp_path):
    modules, imports = _fake_tree(tmp_path, FAKE)
    top = import_graph(imports, modules, count_functions=False)
    every = import_graph(imports, modules, count_functions=True)
    assert strongly_connected(top) == [["animus3d_io.a", "animus3d_io.b"]]
    assert strongly_connected(every) == [
        ["animus3d_io", "animus3d_io.api", "animus3d_io.formats.ply"],  # api imports the formats inside load()
        ["animus3d_io.a", "animus3d_io.b"],
        ["animus3d_io.c", "animus3d_io.d"],
    ]
    text = "\n".join(describe_cycles(every, tmp_path))
    assert "animus3d_io/c.py:2: animus3d_io.c imports animus3d_io.d (inside a function)" in text
    assert "animus3d_io/d.py:1: animus3d_io.d imports animus3d_io.c" in text
