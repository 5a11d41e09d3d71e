"""`hil fly` where no flight happens: an unreachable tcp: vehicle, a flight interrupted before the vehicle answered."""

from __future__ import annotations

import json
import signal
import subprocess

import pytest
from fly_support import ROOT, Running, env, hil

pytestmark = pytest.mark.integration


def test_unreachable_tcp_vehicle_is_one_error_line_and_no_run_directory(tmp_path, instance):
    out = tmp_path / "run"
    port = 5760 + instance  # nothing listens here in the test's network namespace
    r = subprocess.run(hil("fly", "S2-T4", "--vehicle", f"tcp:127.0.0.1:{port}", "--out", str(out)), cwd=ROOT,
                       env=env(), capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    assert r.stdout == ""  # no library noise ("... sleeping")
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: --vehicle tcp:127.0.0.1:{port}: no vehicle accepts"), r.stderr
    assert not out.exists()


def test_a_flight_interrupted_before_the_vehicle_answered_is_marked_not_started(tmp_path, instance):
    out = tmp_path / "run"
    with Running(hil("fly", "S2-T4", "--vehicle", f"udpin:127.0.0.1:{14540 + instance}", "--out", str(out))) as run:
        run.wait_line(r"fly: connect", 30)
        run.proc.send_signal(signal.SIGINT)
        code, stdout, stderr = run.finish(30)
    assert code == 1
    m = json.loads((out / "metrics.json").read_text())
    assert m["fly"]["result"] == "not started" and "interrupted" in m["fly"]["reason"]
    report = (out / "report.md").read_text()
    assert "not started" in report and "n/a" not in report  # no table of missing scores
    assert "NOT STARTED" in stdout and "n/a" not in stdout
