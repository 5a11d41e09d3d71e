"""Every pointer into the tree that the docs give exists: file paths and module names in README.md, docs/*.md,
the package READMEs and the docstrings of the packages.

A pointer is a path whose first part is a top-level entry of the tree (``hil/fly/children.py``,
``docs/CONTRACT.md``), a relative markdown link, a partial path to a Python file or doc
(``controllers/pid.py``, ``CONTRACT.md``: found at the end of some file's path) or a dotted module name
(``firmware_model.crazyflie.firmware_params``, the name after the last module defined in it).
Not pointers into this tree, not checked: paths of a run directory (``plots/S2-T4.png``;
``DIR/report.md``, an upper-case first part is a placeholder) and other projects' files
(``cflib/crtp/udpdriver.py`` of an installed package, "cflib's examples/...", ``src/...c``).
"""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("hil", "firmware_model", "mocap_bridge", "safety", "trajectories", "bench", "tools", "tests")
TOP = {p.name for p in ROOT.iterdir() if not p.name.startswith(".")}
FILES = [p.relative_to(ROOT).as_posix() for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
TREE = [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*.*") if not any(
    part.startswith(".") or part == "__pycache__" for part in p.relative_to(ROOT).parts)]
OTHERS = r"(?<!'s )"  # "cflib's examples/..." is another project's file
PATH = re.compile(OTHERS + r"(?<![\w./:-])((?:[A-Za-z_][\w-]*/)+[\w.-]*\w)(?![\w*<>{}])")
PY_FILE = re.compile(OTHERS + r"(?<![\w./:-])((?:[A-Za-z_]\w*/)*[A-Za-z_][\w-]*\.(?:py|md))\b")
MODULE = re.compile(rf"(?<![\w./])((?:{'|'.join(PACKAGES[:-1])})(?:\.\w+)+)")
RUN_OUTPUTS = ("report.md", "mse.md", "dtw.md")  # what a run or campaign directory holds (docs/CONTRACT.md)
METRICS_SECTIONS = ("safety",)  # metrics.json sections named like a package: ``safety.failsafe`` is a key
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)]*)?\)")


def _docs() -> list[Path]:
    found = [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]
    return found + [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("README.md")]


def _docstrings(path: Path) -> str:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = [tree, *(n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                  ast.ClassDef)))]
    return "\n".join(d for n in nodes if (d := ast.get_docstring(n, clean=False)))


def _defines(module: Path, name: str) -> bool:
    """Return True when ``module`` (a .py file) binds ``name`` at top level (def, class, assignment, import)."""
    for node in ast.parse(module.read_text(encoding="utf-8")).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
            return True
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(
            node, (ast.AnnAssign, ast.AugAssign)) else []
        if any(isinstance(t, ast.Name) and t.id == name for t in targets):
            return True
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            if any((a.asname or a.name).split(".")[0] == name for a in node.names):
                return True
    return False


def _module_dead(dotted: str) -> str | None:
    """Return why ``dotted`` names nothing in the tree, or None when its modules (and first name) exist."""
    parts = dotted.split(".")
    here = ROOT
    for i, part in enumerate(parts):
        if (here / part).is_dir():
            here = here / part
            continue
        if (here / f"{part}.py").is_file():
            here = here / f"{part}.py"
            if i + 1 < len(parts) and not _defines(here, parts[i + 1]):
                return f"{here.relative_to(ROOT)} defines no {parts[i + 1]}"
            return None
        init = here / "__init__.py"
        if init.is_file() and _defines(init, part):
            return None
        if i == 1 and parts[0] in METRICS_SECTIONS:
            return None
        return f"no module or name {'.'.join(parts[:i + 1])}"
    return None


def _external(path: str) -> bool:
    """Return True for a path inside an installed third-party package (``cflib/crtp/udpdriver.py``)."""
    first, sep, _ = path.partition("/")
    return bool(sep) and first not in TOP and first.isidentifier() and importlib.util.find_spec(first) is not None


def _dead(text: str, base: Path) -> list[str]:
    dead = []
    for path in PATH.findall(text):
        path = path.rstrip(".")
        if path.split("/")[0] in TOP and not (ROOT / path).exists() and not any(c in path for c in "<>*{"):
            dead.append(path)
    for path in PY_FILE.findall(text):
        # a bare x.py may well be another project's; a bare report.md is a run's output
        checked = "/" in path or (path.endswith(".md") and path not in RUN_OUTPUTS)
        if checked and not _external(path) and not path.split("/")[0].isupper():
            if not any(f == path or f.endswith("/" + path) for f in TREE):
                dead.append(path)
    for dotted in MODULE.findall(text):
        why = _module_dead(dotted.rstrip("."))
        if why:
            dead.append(f"{dotted} ({why})")
    return dead


def _links(doc: Path) -> list[str]:
    text = doc.read_text(encoding="utf-8")
    return [link for link in LINK.findall(text) if "://" not in link and not link.startswith("mailto:")
            and not (doc.parent / link).exists()]


@pytest.mark.unit
def test_every_path_and_link_in_the_docs_exists():
    dead = {}
    for doc in _docs():
        found = _dead(doc.read_text(encoding="utf-8"), doc.parent) + _links(doc)
        if found:
            dead[doc.relative_to(ROOT).as_posix()] = sorted(set(found))
    assert dead == {}


@pytest.mark.unit
def test_every_path_and_module_a_docstring_names_exists():
    dead = {}
    for rel in FILES:
        found = _dead(_docstrings(ROOT / rel), (ROOT / rel).parent)
        if found:
            dead[rel] = sorted(set(found))
    assert dead == {}


@pytest.mark.unit
def test_a_dead_pointer_is_found():
    text = ("see hil/fly_gains.py, ``controllers/nonesuch.py``, [x](docs/GONE.md), DESIGN.md and "
            "``hil.fly.children.nope``")
    assert set(_dead(text, ROOT)) == {"hil/fly_gains.py", "docs/GONE.md", "controllers/nonesuch.py", "DESIGN.md",
                                      "hil.fly.children.nope (hil/fly/children.py defines no nope)"}
    assert _dead("DIR/report.md, cflib's examples/step-by-step/x.py, ``cflib/crtp/nonesuch.py``", ROOT) == []
