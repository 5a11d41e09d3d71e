"""`hil fly` end to end against the real emulator over UDP: a full session, its tlog, a sped-up session, a refusal."""

from __future__ import annotations

import math
import os
import subprocess

import pytest
from fly_support import ROOT, TRIAL, assert_valid_run_dir, env, flight_rows, fly, hil, metrics, tlog_messages
from instances import flight_slot

from firmware_model.wire.ports import ports

pytestmark = [pytest.mark.slow]

# Stated agreement with the in-process simulation of the same trial: the same flight stack, but over
# MAVLink with a 50 Hz estimate, real send jitter and a takeoff instead of a perfectly settled hover.
MSE_FACTOR = 2.0
RMS_CLOSE_M = 0.002  # m: two error figures this close are the same flight, whatever their ratio


def _simulate(trial: str, controller: str, feedforward: bool, out) -> dict:
    from hil.batch import simulate

    spec = simulate.prepare(trial, controller, feedforward, None)
    return simulate.run(spec, out, plots=False).metrics.as_dict()


@pytest.fixture(scope="module")
def realtime(tmp_path_factory, module_instance):
    out = tmp_path_factory.mktemp("fly") / "run"
    with flight_slot(alone=True):  # real time on the default 0.2 s estimate timeout: no other flight beside it
        code, stdout, stderr = fly(out, instance=module_instance, speed=1.0)
    return out, code, stdout, stderr


@pytest.mark.e2e
@pytest.mark.solo  # the module's real-time flight (fixture ``realtime``)
def test_full_session_completes_and_writes_the_run_directory(realtime):
    out, code, stdout, stderr = realtime
    assert code == 0, stderr
    m = assert_valid_run_dir(out)
    assert m["trajectory"] == TRIAL and m["vehicle"] == "emulated" and m["mode"] == "position"
    assert m["samples"] == 280  # every frame of the 9.31 s trial at 29.97 fps
    assert m["fly"]["result"] == "completed" and m["fly"]["landed"] is True
    assert m["safety"] == {"clamped": 0, "breaches": 0, "failsafe": None}
    assert abs(m["setpoint_rate_hz"] - 29.97) < 0.3
    assert set(m["send_jitter_ms"]) == {"p50", "p99", "max"} and m["send_jitter_ms"]["p50"] < 5.0
    assert "run directory:" in stdout and "MSE" in stdout  # the summary table
    for phase in ("connect", "preflight", "arm", "takeoff", "offboard", "replay", "hold"):
        assert f"fly: {phase}" in stderr
    assert (out / "plots").is_dir() and any((out / "plots").iterdir())


@pytest.mark.e2e
@pytest.mark.solo  # the module's real-time flight (fixture ``realtime``)
def test_tracking_matches_the_in_process_simulation(realtime, tmp_path):
    out, code, _, stderr = realtime
    assert code == 0, stderr
    flown = metrics(out)
    sim = _simulate(TRIAL, "pid", False, tmp_path / "sim")
    for axis in ("x", "z"):
        ratio = flown["mse"][axis] / sim["mse"][axis]
        assert 1 / MSE_FACTOR <= ratio <= MSE_FACTOR, (axis, flown["mse"], sim["mse"])
    # the reference column is the same placed trajectory in both
    ref_fly = [r[1:4] for r in flight_rows(out)]
    ref_sim = [r[1:4] for r in flight_rows(tmp_path / "sim")]
    assert ref_fly == ref_sim


@pytest.mark.e2e
def test_tlog_holds_every_setpoint_at_video_rate(realtime):
    out, code, _, stderr = realtime
    assert code == 0, stderr
    counts, setpoints = tlog_messages(out / "session.tlog")
    # both directions are recorded: our commands and heartbeats, the vehicle's telemetry and ACKs
    for kind in ("HEARTBEAT", "COMMAND_LONG", "COMMAND_ACK", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"):
        assert counts[kind] > 0, counts
    m = metrics(out)
    assert len(setpoints) >= m["samples"] + 30  # the trajectory, plus > 1 s of pre-OFFBOARD stream and the hold
    assert all(sp.type_mask == 2552 and sp.coordinate_frame == 1 for sp in setpoints)
    stamps = [sp._timestamp for sp in setpoints]
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert abs(rate - 29.97) < 0.6, rate
    gaps = sorted(b - a for a, b in zip(stamps, stamps[1:]))
    assert gaps[len(gaps) // 2] == pytest.approx(1 / 29.97, abs=0.003)
    # NED at the boundary: the placed start (0, 0, 1) z-up is (0, 0, -1) NED
    assert (setpoints[0].x, setpoints[0].y, setpoints[0].z) == pytest.approx((0.0, 0.0, -1.0), abs=1e-6)


@pytest.mark.e2e
def test_signed_session_at_speed_5_keeps_its_shape(tmp_path, instance):
    key = tmp_path / "signing.key"
    key.write_text(os.urandom(32).hex() + "\n")
    out = tmp_path / "run"
    code, _, stderr = fly(out, "--controller", "mellinger", "--feedforward", "--signing-key", str(key),
                          instance=instance, speed=5.0)
    assert code == 0, stderr
    m = assert_valid_run_dir(out)
    _, setpoints = tlog_messages(out / "session.tlog")
    assert all(sp.get_msgbuf()[2] & 0x01 for sp in setpoints)  # MAVLINK_IFLAG_SIGNED on every setpoint
    assert m["fly"]["clock"] == "vehicle" and m["mode"] == "feedforward"
    assert abs(m["setpoint_rate_hz"] - 29.97) < 0.6  # in vehicle time: the same session, only sooner
    lo, hi = m["fly"]["replay_time_boot_ms"]
    replay = [sp for sp in setpoints if lo <= sp.time_boot_ms <= hi]
    assert len(replay) == m["samples"] == 280
    assert all(sp.type_mask == 2048 for sp in setpoints)  # feedforward: one setpoint type throughout
    span_wall = replay[-1]._timestamp - replay[0]._timestamp
    assert span_wall < 0.5 * 9.31, span_wall  # 5x: the 9.31 s trial replays in about 1.9 s of host time
    assert (hi - lo) / 1000.0 == pytest.approx(9.31, abs=0.01)  # in vehicle time the replay spans the trial
    sim = _simulate(TRIAL, "mellinger", True, tmp_path / "sim")
    for axis in ("x", "z"):
        ratio = m["mse"][axis] / sim["mse"][axis]
        # with feedforward mellinger tracks S3-T3 within ~1 mm rms, and the session starts from a hover its settle
        # phase left within millimetres: below RMS_CLOSE_M of each other the two are the same shape
        close = abs(math.sqrt(m["mse"][axis]) - math.sqrt(sim["mse"][axis])) < RMS_CLOSE_M
        assert close or 1 / MSE_FACTOR <= ratio <= MSE_FACTOR, (axis, m["mse"], sim["mse"])


@pytest.mark.integration
def test_unsafe_trajectory_is_refused_before_anything_starts(tmp_path, instance):
    traj = tmp_path / "wide.csv"  # a 3 m sweep: leaves the default 2 m fence
    rows = "\n".join(f"{k / 30:.6f},{3.0 * k / 59:.6f},0.000000" for k in range(60))
    traj.write_text(f"# kickflight-trajectory v1\n# id: wide\n# fps: 30\n# source: test\nt,x,z\n{rows}\n")
    out = tmp_path / "run"
    proc = subprocess.run(hil("fly", str(traj), "--vehicle", "emulated", "--instance", str(instance), "--out", str(out)),
                          cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: wide: refused by the safety check"), lines
    assert "fence" in lines[0] and "nothing was started or armed" in lines[0]
    assert not out.exists()  # nothing started, nothing written


@pytest.mark.integration
def test_bad_options_are_usage_errors(tmp_path, instance):
    for args, field in ((("--speed", "0"), "--speed"), (("--vehicle", "bogus"), "--vehicle"),
                        (("--speed", "nan"), "--speed")):
        argv = ["fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--out", str(tmp_path / "r"), *args]
        proc = subprocess.run(hil(*argv), cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith("error:") and field in proc.stderr


@pytest.mark.integration
def test_a_second_host_on_the_same_instance_is_refused(tmp_path, instance):
    """pymavlink's udpin shares ports (SO_REUSEADDR): two sessions would command one vehicle. Refused instead."""
    import socket

    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a pymavlink/MAVSDK peer binds it
    other.bind(("0.0.0.0", ports(instance).api_target))
    try:
        out = tmp_path / "run"
        proc = subprocess.run(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(instance), "--out", str(out)),
                              cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
    finally:
        other.close()
    assert proc.returncode == 2
    port = ports(instance).api_target
    assert proc.stderr.startswith(f"error: --vehicle udpin:0.0.0.0:{port}: UDP port {port} is already in use")
    assert "started the emulated vehicle" not in proc.stderr and not out.exists()
