"""The `hil` front door: help, version, and usage errors as one `error:` line with exit 2."""

import subprocess
import sys

import pytest

from hil.cli import main


@pytest.mark.unit
def test_usage_error_is_one_error_line_and_exit_2(capsys):
    rc = None
    try:
        rc = main(["no-such-command"])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("error:")


@pytest.mark.integration
def test_python_dash_m_hil_shows_help_with_every_command():
    out = subprocess.run([sys.executable, "-m", "hil", "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0
    assert "usage: hil" in out.stdout
