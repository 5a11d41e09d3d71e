"""The tree keeps its shape: no function over 80 lines, no import cycle of modules or packages, layering kept.

The import graph is read with ``ast`` from the source (no module is imported):
an edge A -> B for every ``import B`` / ``from B import ...`` / ``from . import
B`` in A, at any depth (function-local imports too: a cycle through a lazy
import is still a cycle of design), ``if TYPE_CHECKING:`` imports included (a
type a module needs is a dependency, even when it is never imported at run
time), between the modules of the five packages and bench. Cycles are looked
for between modules, between top-level packages and between the subpackages
of ``hil`` and ``firmware_model``.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("hil", "firmware_model", "mocap_bridge", "safety", "trajectories", "bench")
MAX_FUNCTION_LINES = 80
# package -> packages it must not import (docs/CONTRACT.md "Layout", shared DESIGN.md)
FORBIDDEN = {
    "firmware_model": ("hil", "mocap_bridge", "bench"),
    "safety": ("hil", "firmware_model", "mocap_bridge", "bench"),
    "trajectories": ("hil", "firmware_model", "mocap_bridge", "safety", "bench"),
    "mocap_bridge": ("hil", "bench"),
}


def _sources() -> dict[str, Path]:
    mods: dict[str, Path] = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            mods[".".join(parts)] = path
    return mods


SOURCES = _sources()


def _imports(module: str, tree: ast.AST, known: set[str] | dict[str, Path] | None = None,
             is_package: bool = False) -> set[str]:
    """Return the project modules ``module`` imports (resolved to the longest known module name)."""
    known = SOURCES if known is None else known
    found: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]

    def resolve(name: str) -> None:
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in known:
                if cand != module:
                    found.add(cand)
                return

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                resolve(alias.name)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # from . import x / from ..pkg import y: relative to this module's package
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)] if node.level > 1 else anchor
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:  # `from pkg import mod` imports pkg.mod when it is a module
                resolve(f"{base}.{alias.name}" if base else alias.name)
            if base:
                resolve(base)
    return found


@functools.cache
def _graph() -> dict[str, set[str]]:
    return {m: _imports(m, ast.parse(p.read_text(encoding="utf-8")), is_package=p.name == "__init__.py")
            for m, p in SOURCES.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """Return one import cycle as a path (first == last), or None."""
    WHITE, GREY, BLACK = 0, 1, 2
    graph = {m: deps for m, deps in graph.items()}
    for deps in list(graph.values()):
        for d in deps:
            graph.setdefault(d, set())
    color = {m: WHITE for m in graph}
    stack: list[str] = []

    def dfs(m: str) -> list[str] | None:
        color[m] = GREY
        stack.append(m)
        for n in sorted(graph[m]):
            if color[n] == GREY:
                return stack[stack.index(n):] + [n]
            if color[n] == WHITE and (found := dfs(n)):
                return found
        stack.pop()
        color[m] = BLACK
        return None

    for m in sorted(graph):
        if color[m] == WHITE and (found := dfs(m)):
            return found
    return None


def _package_graph(graph: dict[str, set[str]], parent: str, depth: int) -> dict[str, set[str]]:
    """Collapse the module graph to units ``parent.x`` (hil's or firmware_model's subpackages) or top packages.

    A module directly in ``parent`` (``hil.cli``) is a unit of its own.
    """
    def unit(m: str) -> str:
        parts = m.split(".")
        return ".".join(parts[:depth]) if m.startswith(parent) else parts[0]

    out: dict[str, set[str]] = {}
    for m, deps in graph.items():
        out.setdefault(unit(m), set()).update(unit(d) for d in deps if unit(d) != unit(m))
    return out


@pytest.mark.sim
def test_the_import_graph_of_modules_has_no_cycle():
    assert _cycle(_graph()) is None, f"import cycle: {' -> '.join(_cycle(_graph()) or [])}"


@pytest.mark.unit
def test_packages_and_firmware_model_subpackages_form_no_cycle():
    graph = _graph()
    for g in (_package_graph(graph, "\0", 1), _package_graph(graph, "firmware_model.", 2),
              _package_graph(graph, "hil.", 2)):
        found = _cycle(g)
        assert found is None, f"cycle between packages: {' -> '.join(found or [])}"


@pytest.mark.unit
@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_packages_never_import_higher_ones(package):
    graph = _graph()
    bad = sorted(f"{m} -> {d}" for m, deps in graph.items() if m.split(".")[0] == package
                 for d in deps if d.split(".")[0] in FORBIDDEN[package])
    assert not bad, "layering broken: " + ", ".join(bad)


@pytest.mark.unit
def test_the_checker_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


@pytest.mark.unit
def test_the_checker_counts_type_checking_and_relative_imports():
    known = {"pkg", "pkg.a", "pkg.b", "pkg.sub", "pkg.sub.c"}
    rel = ast.parse("from . import b\nfrom .sub import c\n")
    assert _imports("pkg.a", rel, known) == {"pkg", "pkg.b", "pkg.sub", "pkg.sub.c"}
    up = ast.parse("from ..a import thing\n")
    assert _imports("pkg.sub.c", up, known) == {"pkg.a"}
    typed = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.b import B\n")
    assert _imports("pkg.a", typed, known) == {"pkg.b"}
    # a planted relative-import cycle is found
    graph = {"pkg.a": _imports("pkg.a", ast.parse("from . import b\n"), known),
             "pkg.b": _imports("pkg.b", ast.parse("from .a import x\n"), known)}
    assert _cycle(graph) == ["pkg.a", "pkg.b", "pkg.a"]


@pytest.mark.unit
def test_every_package_says_what_it_owns():
    bare = sorted(str(p.relative_to(ROOT)) for p in SOURCES.values()
                  if p.name == "__init__.py" and not ast.get_docstring(ast.parse(p.read_text(encoding="utf-8"))))
    assert not bare, "packages without a docstring: " + ", ".join(bare)


@pytest.mark.sim
def test_no_function_is_over_80_lines():
    long = []
    for p in SOURCES.values():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(ROOT)}:{node.lineno} {node.name} ({n})")
    assert not long, "functions over 80 lines: " + ", ".join(sorted(long))


LAZY_ALLOWED = "hil/commands/"  # a command imports its machinery in run(): `hil --help` stays fast


def _bare_local_imports(module: str, source: str, is_package: bool = False) -> list[int]:
    """Return the lines of function-local imports of project modules with no comment on them or the line before."""
    lines = source.splitlines()
    bare = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                visit(child, True)
            elif in_function and isinstance(child, (ast.Import, ast.ImportFrom)):
                if _imports(module, child, is_package=is_package) or getattr(child, "level", 0):
                    said = lines[child.lineno - 2: child.end_lineno] if child.lineno > 1 else lines[:child.end_lineno]
                    if not any("#" in line for line in said):
                        bare.append(child.lineno)
            else:
                visit(child, in_function)

    visit(ast.parse(source), False)
    return bare


@pytest.mark.unit
def test_project_imports_sit_at_module_top_unless_a_comment_says_why():
    found = []
    for module, path in SOURCES.items():
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith(("bench/", LAZY_ALLOWED)):
            continue
        lines = _bare_local_imports(module, path.read_text(encoding="utf-8"), path.name == "__init__.py")
        found += [f"{rel}:{n}" for n in lines]
    assert not found, "function-local imports of project modules without a comment saying why: " + ", ".join(found)


@pytest.mark.unit
def test_the_import_checker_finds_a_planted_bare_local_import():
    planted = "def f():\n    from hil.vehicle import client\n    return client\n"
    assert _bare_local_imports("hil.x", planted) == [2]
    assert _bare_local_imports("hil.x", "def f():\n    from . import client\n") == [2]
    said = "def f():\n    # lazy: loads numba\n    from hil.vehicle import client\n    return client\n"
    assert _bare_local_imports("hil.x", said) == []
    assert _bare_local_imports("hil.x", "def f():\n    import json\n") == []  # third-party and stdlib: not ours
