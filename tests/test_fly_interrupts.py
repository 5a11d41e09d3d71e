"""`hil fly` interrupted mid-flight: Ctrl-C lands and writes the run directory; a dead emulator is reported."""

from __future__ import annotations

import os
import signal
import time

import pytest
from fly_support import TRIAL, Running, assert_valid_run_dir, flight_rows, hil, tlog_messages

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

MID_REPLAY = r"fly: replay +([2-9]\d)\.\d%"  # a progress line past 20 %


def _last_vehicle_row(run_dir) -> dict[str, str]:
    lines = (run_dir / "telemetry.csv").read_text().splitlines()
    head = lines[0].split(",")
    rows = [dict(zip(head, ln.split(","))) for ln in lines[1:] if ",vehicle," in ln]
    return rows[-1]


def _assert_gone(pid: int) -> None:
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_ctrl_c_mid_flight_lands_and_leaves_a_valid_run_directory(tmp_path, instance):
    out = tmp_path / "run"
    with Running(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--speed", "4", "--out", str(out))) as run:
        pid = int(run.wait_line(rf"started the emulated vehicle \(instance {instance}, pid (\d+)\)", 60).group(1))
        run.wait_line(MID_REPLAY, 120)
        run.proc.send_signal(signal.SIGINT)
        code, stdout, stderr = run.finish(90)
    assert code == 1, stderr
    _assert_gone(pid)  # the emulator was stopped, not orphaned
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: interrupted by SIGINT") and str(out) in last
    m = assert_valid_run_dir(out)
    assert 0 < m["samples"] < 280
    assert m["fly"]["result"] == "aborted" and m["fly"]["landed"] is True
    row = _last_vehicle_row(out)
    assert row["armed"] == "0" and row["landed_state"] == "1"  # on the ground, disarmed, before we left
    assert "ABORTED" in stdout  # the summary table still prints


def test_emulator_killed_mid_flight_is_a_clear_abort_with_a_partial_run_directory(tmp_path, instance):
    out = tmp_path / "run"
    with Running(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--speed", "4", "--out", str(out))) as run:
        pid = int(run.wait_line(rf"started the emulated vehicle \(instance {instance}, pid (\d+)\)", 60).group(1))
        run.wait_line(MID_REPLAY, 120)
        os.kill(pid, signal.SIGKILL)
        code, _, stderr = run.finish(60)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: the emulated vehicle was killed by SIGKILL mid-flight"), last
    m = assert_valid_run_dir(out)
    assert 0 < m["samples"] < 280
    assert m["fly"]["result"] == "aborted" and m["fly"]["phase"] == "replay"


def test_kill_9_of_the_host_leaves_valid_incremental_records_and_no_orphan(tmp_path, instance):
    out = tmp_path / "run"
    with Running(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--speed", "3", "--out", str(out))) as run:
        pid = int(run.wait_line(rf"started the emulated vehicle \(instance {instance}, pid (\d+)\)", 60).group(1))
        pct = int(run.wait_line(r"fly: replay +([3-9]\d)\.\d%", 120).group(1))
        run.proc.kill()
        run.proc.wait()
    rows = flight_rows(out)  # a valid CSV: whole rows, header first
    counts, setpoints = tlog_messages(out / "session.tlog")
    assert counts["HEARTBEAT"] > 0 and len(setpoints) > 0
    tele = (out / "telemetry.csv").read_text().splitlines()
    assert tele[0].startswith("host_t,") and len(tele) > 100
    # flushed at least once a host second: what may be lost is one host second of replay, which in
    # trajectory time is the vehicle's clock rate as telemetry.csv recorded it (about 3 at --speed 3)
    veh = [(float(f[0]), float(f[1])) for f in (ln.split(",") for ln in tele[1:]) if f[2] == "vehicle"]
    h1, v1 = veh[-1]
    h0, v0 = next((h, v) for h, v in reversed(veh) if h1 - h >= 1.0)
    rate = (v1 - v0) / (h1 - h0)
    assert len(rows) > 0 and rows[-1][0] >= pct / 100 * 280 / 29.97 - rate * 1.0 - 2 / 29.97
    assert not (out / "metrics.json").exists()  # never a half-written metrics file
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:  # the kernel SIGTERMs the emulator when its parent dies
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        os.kill(pid, signal.SIGKILL)
        raise AssertionError("the emulator outlived a kill -9 of hil fly")
