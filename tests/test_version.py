import pytest

"""One version number: hil.__version__; pyproject.toml reads it, docs/CONTRACT.md's changelog heads with it."""

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import hil

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.unit
def test_pyproject_takes_its_version_from_hil():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert "version" not in project["project"] and "version" in project["project"]["dynamic"]
    assert project["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "hil.__version__"}


@pytest.mark.unit
def test_the_contract_changelog_heads_with_the_version():
    text = (ROOT / "docs" / "CONTRACT.md").read_text(encoding="utf-8")
    changelog = text[text.index("\n## Changelog\n"):]
    assert re.findall(r"^### (\S+)", changelog, flags=re.M)[0] == hil.__version__


@pytest.mark.unit
def test_no_doc_states_another_version_of_kickflight():
    docs = [ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *ROOT.glob("*/README.md")]
    for doc in docs:
        text = doc.read_text(encoding="utf-8")
        for version in re.findall(r"kickflight[ ,]+(?:version )?v?(\d+\.\d+\.\d+)", text, flags=re.I):
            assert version == hil.__version__, f"{doc.relative_to(ROOT)} says kickflight {version}"
        if doc.name != "CONTRACT.md":  # the one changelog
            assert not re.search(r"^[-*#]+ *v?\d+\.\d+\.\d+\b", text, flags=re.M), f"{doc.name} keeps a changelog"


@pytest.mark.integration
def test_hil_version_prints_it():
    out = subprocess.run([sys.executable, "-m", "hil", "--version"], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == f"kickflight {hil.__version__}"
