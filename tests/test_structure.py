"""The tree keeps its shape: no source file over 400 lines, no function over 80, no import cycle, layering kept.

The import graph is read with ``ast`` from the source (no module is imported):
an edge A -> B for every ``import B`` / ``from B import ...`` in A, at any
depth (function-local imports too: a cycle through a lazy import is still a
cycle of design), between the modules of the five packages, firmware_model's
subpackages and bench. ``if TYPE_CHECKING:`` imports are left out: they
never run.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("hil", "firmware_model", "mocap_bridge", "safety", "trajectories", "bench")
MAX_FILE_LINES = 400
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


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def _imports(module: str, tree: ast.AST) -> set[str]:
    """Return the project modules ``module`` imports (resolved to the longest known module name)."""
    found: set[str] = set()

    def resolve(name: str) -> None:
        parts = name.split(".")
        for k in range(len(parts), 0, -1):
            cand = ".".join(parts[:k])
            if cand in SOURCES:
                if cand != module:
                    found.add(cand)
                return

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                for alias in child.names:
                    resolve(alias.name)
            elif isinstance(child, ast.ImportFrom) and child.module and child.level == 0:
                for alias in child.names:  # `from pkg import mod` imports pkg.mod when it is a module
                    resolve(f"{child.module}.{alias.name}")
            visit(child)

    visit(tree)
    return found


@functools.cache
def _graph() -> dict[str, set[str]]:
    return {m: _imports(m, ast.parse(p.read_text(encoding="utf-8"))) for m, p in SOURCES.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """Return one import cycle as a path (first == last), or None."""
    WHITE, GREY, BLACK = 0, 1, 2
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
    """Collapse the module graph to units ``parent.x`` (firmware_model's subpackages) or top packages."""
    def unit(m: str) -> str:
        parts = m.split(".")
        return ".".join(parts[:depth]) if m.startswith(parent) else parts[0]

    out: dict[str, set[str]] = {}
    for m, deps in graph.items():
        out.setdefault(unit(m), set()).update(unit(d) for d in deps if unit(d) != unit(m))
    return out


def test_the_import_graph_of_modules_has_no_cycle():
    assert _cycle(_graph()) is None, f"import cycle: {' -> '.join(_cycle(_graph()) or [])}"


def test_packages_and_firmware_model_subpackages_form_no_cycle():
    graph = _graph()
    for g in (_package_graph(graph, "\0", 1), _package_graph(graph, "firmware_model.", 2)):
        found = _cycle(g)
        assert found is None, f"cycle between packages: {' -> '.join(found or [])}"


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_lower_packages_never_import_higher_ones(package):
    graph = _graph()
    bad = sorted(f"{m} -> {d}" for m, deps in graph.items() if m.split(".")[0] == package
                 for d in deps if d.split(".")[0] in FORBIDDEN[package])
    assert not bad, "layering broken: " + ", ".join(bad)


def test_the_checker_finds_a_planted_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_no_source_file_is_over_400_lines():
    long = sorted(f"{p.relative_to(ROOT)} ({n})" for p in SOURCES.values()
                  if (n := p.read_text(encoding="utf-8").count("\n")) > MAX_FILE_LINES)
    assert not long, "files over 400 lines: " + ", ".join(long)


def test_no_function_is_over_80_lines():
    long = []
    for p in SOURCES.values():
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(ROOT)}:{node.lineno} {node.name} ({n})")
    assert not long, "functions over 80 lines: " + ", ".join(sorted(long))
