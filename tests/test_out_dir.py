"""`--out` on a directory that cannot be written (issue 14): one `error:` line and exit 2, before anything runs.

Before: `hil campaign --out` on an existing read-only directory ended in "internal error: OSError",
exit 1, after the simulations had run. The read-only directory is a real read-only tmpfs, mounted
in a private mount namespace (`unshare -m`), since root ignores permission bits.
"""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from fly_support import ROOT, env

pytestmark = [pytest.mark.integration,  # unshare(1) and hil in a mount namespace: processes
              pytest.mark.skipif(shutil.which("unshare") is None, reason="needs unshare(1) for a read-only mount")]


def _in_readonly_mount(tmp_path, *hil_args: str) -> subprocess.CompletedProcess:
    ro = tmp_path / "ro"
    ro.mkdir()
    args = " ".join(f"'{a}'" for a in hil_args).replace("{RO}", str(ro))
    script = f"mount -t tmpfs -o ro none '{ro}' && exec '{sys.executable}' -m hil {args}"
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], cwd=ROOT, env=env(), capture_output=True, text=True,
                          timeout=120)
    if "mount:" in proc.stderr or "unshare:" in proc.stderr:
        pytest.skip(f"cannot make a read-only mount here: {proc.stderr.strip()}")
    return proc


@pytest.mark.parametrize("command", [
    ("campaign", "S2-T4", "--controllers", "pid", "--out", "{RO}"),
    ("fly", "S2-T4", "--vehicle", "emulated", "--out", "{RO}"),
    ("simulate", "S2-T4", "--controller", "pid", "--out", "{RO}"),
])
def test_out_on_a_read_only_directory_is_one_error_line_and_exit_2(tmp_path, command):
    proc = _in_readonly_mount(tmp_path, *command)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Read-only file system" in lines[0], lines
    assert "internal error" not in proc.stderr and "started the emulated vehicle" not in proc.stderr
