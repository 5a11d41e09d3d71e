"""`hil emulate` as a command: its errors, its clean stop, its fault flags and its ground-truth log."""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink (see test_vehicle_signing)
from emulate_harness import ROOT, command, connect, start_emulator, wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402

pytestmark = pytest.mark.integration

M = mavutil.mavlink


def _hil(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", "emulate", *args], cwd=ROOT, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("args, field", [
    (["--speed", "0"], "--speed"),
    (["--loss", "1.5"], "--loss"),
    (["--latency-ms", "-5"], "--latency-ms"),
    (["--estimate-dropout", "soon"], "--estimate-dropout"),
    (["--controller", "bangbang"], "--controller"),
    (["--signing-key", "/nonexistent/key"], "/nonexistent/key"),
    (["--truth-rate", "5000"], "--truth-rate"),
    (["--lockstep", "--latency-ms", "50"], "--lockstep"),
])
def test_bad_options_exit_2_with_one_error_line_naming_the_option(args, field, instance):
    r = _hil("--instance", str(instance), *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and field in lines[0], r.stderr


def test_signing_key_of_the_wrong_size_is_refused(tmp_path, instance):
    key = tmp_path / "short.key"
    key.write_bytes(b"\x01" * 16)
    r = _hil("--instance", str(instance), "--signing-key", str(key))
    assert r.returncode == 2 and "32 raw bytes or 64 hex" in r.stderr


def test_a_busy_port_is_refused_naming_the_instance(instance):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", ports(instance).api_local))
    try:
        r = _hil("--instance", str(instance))
    finally:
        s.close()
    assert r.returncode == 2 and "busy" in r.stderr and "--instance" in r.stderr


def test_sigint_stops_cleanly_and_the_truth_log_is_valid_csv_at_its_rate(tmp_path, instance):
    truth = tmp_path / "truth.csv"
    emu = start_emulator(instance, "--truth-log", str(truth), "--truth-rate", "100", speed=4.0)
    with open(truth) as fh:  # incremental: readable while the emulator runs
        assert fh.readline().startswith("# kickflight-truth v1")
    time.sleep(1.0)
    assert emu.stop(signal.SIGINT) == 0
    assert "emulate: stopped after" in emu.stderr and "loop late p50" in emu.stderr
    vehicle_s = float(emu.stderr.split("emulate: stopped after ")[1].split(" s vehicle time")[0])
    with open(truth) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    # one row per 10 ms of the vehicle time the emulator says it ran (however fast the loaded host let it run)
    assert vehicle_s > 0.5 and abs(len(rows) - 100 * vehicle_s) <= 11
    t = [float(r["t"]) for r in rows]
    assert all(abs((b - a) - 0.01) < 1e-6 for a, b in zip(t, t[1:]))
    assert float(rows[0]["z"]) == 0.0 and rows[0]["armed"] == "0" and rows[0]["mode"] == "HOLD"


def test_estimate_dropout_window_invalidates_the_estimate_and_refuses_arming(instance):
    emu = start_emulator(instance, "--estimate-dropout", "3:2", speed=4.0)
    try:
        conn = connect(emu)
        assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_SYS_STATUS, 50_000) == M.MAV_RESULT_ACCEPTED
        vision = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        before = wait_for(conn, lambda m: True, "SYS_STATUS", 2.0)
        assert before.onboard_control_sensors_health & vision
        lost = wait_for(conn, lambda m: not m.onboard_control_sensors_health & vision, "SYS_STATUS", 5.0)
        assert lost is not None
        att = wait_for(conn, lambda m: True, "ATTITUDE", 1.0)
        assert 3000 <= att.time_boot_ms <= 5100  # inside the window (vehicle time)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
        back = wait_for(conn, lambda m: m.onboard_control_sensors_health & vision, "SYS_STATUS", 5.0)
        assert back is not None
        lpos = wait_for(conn, lambda m: True, "LOCAL_POSITION_NED", 2.0)
        assert lpos is not None and lpos.time_boot_ms >= 5000
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        conn.close()
    finally:
        assert emu.stop() == 0


def test_latency_and_loss_are_injected_on_the_link(instance):
    emu = start_emulator(instance, "--latency-ms", "100", "--loss", "0.3", speed=1.0)
    try:
        conn = connect(emu)
        sent: dict[int, float] = {}
        rtts = []
        for i in range(1, 11):
            sent[i] = time.monotonic()
            conn.mav.timesync_send(0, i)
            time.sleep(0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            m = conn.recv_match(type="TIMESYNC", blocking=True, timeout=0.2)
            if m is not None and m.tc1 != 0 and m.ts1 in sent:
                rtts.append(time.monotonic() - sent.pop(m.ts1))
        start = time.monotonic()
        n = 0
        while time.monotonic() - start < 1.5:
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
            n += m is not None
        conn.close()
    finally:
        assert emu.stop() == 0
    assert rtts and min(rtts) >= 0.19  # 100 ms each way
    assert 2 <= len(rtts) <= 9  # 0.7 x 0.7 of 10 get through, on average
    assert 30 <= n <= 70  # 50 Hz x 1.5 s x 0.7


def test_profile_vehicle_overrides_are_validated_naming_file_and_key(tmp_path, instance):
    prof = tmp_path / "lab.toml"
    prof.write_text("[vehicle]\nwingspan = 0.3\n")
    r = _hil("--instance", str(instance), "--profile", str(prof))
    assert r.returncode == 2 and f"{prof}: [vehicle].wingspan" in r.stderr
