"""`hil learn -o` and `hil tune -o` refuse an output they could not write before doing the work (exit 2)."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from small_fs import tmpfs

LEARN = ["learn", "S9-T2", "--controller", "pid", "--iterations", "3"]
TUNE = ["tune", "S9-T2", "--controller", "pid", "--budget", "4", "--window", "2", "--jobs", "1"]


def _hil(*argv: str) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "hil", *argv], capture_output=True, text=True, timeout=300)
    return proc, time.monotonic() - start


def _refused(proc: subprocess.CompletedProcess, path: str) -> None:
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: -o ") and path in lines[0], proc.stderr
    assert "iteration" not in proc.stdout and "evaluations" not in proc.stdout + proc.stderr  # nothing was run


@pytest.mark.integration
@pytest.mark.parametrize("cmd, name", [(LEARN, "c.csv"), (TUNE, "g.toml")])
def test_an_output_that_is_a_directory_is_refused_before_the_work(tmp_path, cmd, name):
    (tmp_path / name).mkdir()
    proc, _ = _hil(*cmd, "-o", str(tmp_path / name))
    _refused(proc, str(tmp_path / name))
    assert "is a directory" in proc.stderr


@pytest.mark.integration
@pytest.mark.parametrize("cmd, name", [(LEARN, "c.csv"), (TUNE, "g.toml")])
def test_an_output_on_a_read_only_filesystem_is_refused_before_the_work(tmp_path, cmd, name):
    with tmpfs(tmp_path / "ro", read_only=True) as ro:
        proc, _ = _hil(*cmd, "-o", str(ro / name))
    _refused(proc, str(tmp_path / "ro" / name))
    assert "Read-only file system" in proc.stderr
