"""`hil fly` failsafes on the real emulator: fence breach -> land (issue 7 item 5), OFFBOARD refused."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
from fly_support import ROOT, TRIAL, Running, assert_valid_run_dir, env, fly, hil

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import BRIDGE_READY, EMULATE_READY
from hil.fly.children import bridge_argv, emulator_argv

pytestmark = [pytest.mark.e2e, pytest.mark.slow]

# The lab's fence starts at x = 0.3 m, the trajectory is placed at x = 0.6 m, well inside it; but the
# vehicle stands at the lab origin (0, 0, 0), outside the fence: it takes off out of the fence.
OUTSIDE_HOME_PROFILE = """\
[placement]
origin = [0.6, 0.0, 1.0]
[fence]
min = [0.3, -1.0, 0.2]
max = [1.6, 1.0, 2.0]
margin = 0.1
[failsafe]
action = "land"
"""


def test_a_vehicle_standing_outside_the_fence_is_refused_before_arming(tmp_path, instance):
    # issue 21: the fence holds from arming on. Before, the host armed and took off from x = 0 (outside the
    # 0.3..1.6 m fence), its monitor watched only from OFFBOARD, and the land failsafe fired in the air
    profile = tmp_path / "lab.toml"
    profile.write_text(OUTSIDE_HOME_PROFILE)
    out = tmp_path / "run"
    code, stdout, stderr = fly(out, "--profile", str(profile), instance=instance, speed=3.0)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert "the vehicle stands at x = 0.000, y = 0.000 m, outside the fence (0.3..1.6" in last
    assert "refused before arming" in last
    assert "fly: arm" not in stderr  # never armed
    m = assert_valid_run_dir(out)
    assert m["fly"]["result"] == "not started" and m["samples"] == 0


def _start(argv: list[str], ready: str, log, timeout_s: float = 90.0) -> subprocess.Popen:
    """Start a child whose stdout prints ``ready`` when it is up (stderr to ``log``); return it once it did."""
    with open(log, "w") as err:
        proc = subprocess.Popen(argv, cwd=ROOT, env=env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=err, text=True)
    end = time.monotonic() + timeout_s
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith(ready):
            return proc
        assert time.monotonic() < end, f"{argv[3]} not ready within {timeout_s} s"
    raise AssertionError(f"{argv[3]} exited before it was ready (code {proc.wait()}): {open(log).read()}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.mark.bridge
def test_offboard_refused_when_mocap_stops_before_the_switch(tmp_path, instance):
    """The vehicle flies on bridged mocap; the bridge dies while the host streams for OFFBOARD: refused, landed."""
    from firmware_model.wire.zenoh_session import loopback_config_text

    port = ports(instance).fabric_host
    emu_cfg, bridge_cfg = tmp_path / "emu.json5", tmp_path / "bridge.json5"
    emu_cfg.write_text(loopback_config_text(listen=[f"tcp/127.0.0.1:{port}"]))
    bridge_cfg.write_text(loopback_config_text(connect=[f"tcp/127.0.0.1:{port}"]))
    # at 2x the bridge dies 0.6 s (host) before the switch; the estimate lapses 0.25 s after it
    emulator = _start(emulator_argv(instance=instance, mocap="zenoh", zenoh_config=str(emu_cfg), speed=2.0),
                      EMULATE_READY, tmp_path / "emulator.log")
    bridge = None
    try:
        bridge = _start(bridge_argv(instance=instance, zenoh_config=str(bridge_cfg), speed=2.0),
                        BRIDGE_READY, tmp_path / "bridge.log")
        out = tmp_path / "run"
        with Running(hil("fly", TRIAL, "--vehicle", ports(instance).host_url, "--out", str(out))) as run:
            run.wait_line(r"fly: offboard", 90)  # streaming for > 1 s before the switch: now the mocap dies
            bridge.kill()
            code, _, stderr = run.finish(90)
    finally:
        if bridge is not None:
            _stop(bridge)
        _stop(emulator)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: OFFBOARD refused by the vehicle: MAV_RESULT_TEMPORARILY_REJECTED"), last
    # the vehicle's reason, longer than one STATUSTEXT: sent in chunks, quoted whole
    assert "(vehicle says: 'Switching to OFFBOARD denied: no local position estimate')" in last, last
    m = assert_valid_run_dir(out)
    assert m["samples"] == 0 and m["fly"]["phase"] == "land"


STALE_HOLD_PROFILE = """\
[failsafe]
action = "hold"
mocap_timeout_s = 0.2
"""


# The dropout flights replay S9-T1 (46.98 s, smooth; 1409 frames) and lose the estimate at 27-30 s of vehicle
# time. The host connects first and waits for the vehicle, so vehicle time 0 is the start of the session: the
# replay starts 14-20 s into it (takeoff, > 1 s stream, the settle to within 2 mm of the start point, longer when
# the host is starved: each host second is 4 vehicle seconds), so the dropout falls inside it with room on both
# sides (with S3-T3, 9.31 s, and a dropout at 21 s, a late replay once met the dropout in the settle).
DROPOUT_TRIAL, DROPOUT_FRAMES, DROPOUT = "S9-T1", 1409, "27:3"


def _fly_through_a_dropout(tmp_path, profile_text: str, instance: int) -> tuple[int, str, Path]:
    """Fly by URL on an emulator that loses its position estimate mid-replay; return (code, stderr, run dir).

    The host follows the sped-up clock by itself. The flight ends at the failsafe: the rest of the trial is not flown.
    """
    profile = tmp_path / "lab.toml"
    profile.write_text(profile_text)
    out = tmp_path / "run"
    emulator = None
    try:
        with Running(hil("fly", DROPOUT_TRIAL, "--vehicle", ports(instance).host_url, "--profile", str(profile),
                         "--out", str(out))) as run:
            run.wait_line(r"fly: connect", 60)
            # in lockstep, as `hil fly --vehicle emulated` runs it: without, a host starved for 0.25 s (load 12)
            # let the 4x vehicle's offboard loss (COM_OF_LOSS_T, 1 s of vehicle time) fire before the dropout did
            emulator = _start(emulator_argv(instance=instance, speed=4.0, lockstep=True,
                                            extra=("--estimate-dropout", DROPOUT)),
                              EMULATE_READY, tmp_path / "emulator.log")
            code, _, stderr = run.finish(90)
    finally:
        if emulator is not None:
            _stop(emulator)
    return code, stderr, out


def test_estimate_dropout_mid_replay_triggers_the_failsafe_and_lands(tmp_path, instance):
    """The vehicle loses its position estimate mid-replay: stale estimate -> HOLD (refused without one) -> land."""
    code, stderr, out = _fly_through_a_dropout(tmp_path, STALE_HOLD_PROFILE, instance=instance)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: failsafe (estimate)") and "mocap_timeout_s 0.2" in last and "-> hold" in last
    assert "HOLD refused by the vehicle" in stderr and "landing instead" in stderr
    m = assert_valid_run_dir(out)
    assert m["safety"]["failsafe"]["kind"] == "estimate"
    assert 0 < m["samples"] < DROPOUT_FRAMES and m["fly"]["landed"] is True, stderr


PATIENT_PROFILE = """[failsafe]
mocap_timeout_s = 5.0
"""


def test_vehicle_leaving_offboard_on_its_own_stops_the_replay_and_is_reported(tmp_path, instance):
    """With a patient host monitor, the vehicle's own failsafe (estimate lost > 1 s -> LAND) acts first."""
    code, stderr, out = _fly_through_a_dropout(tmp_path, PATIENT_PROFILE, instance=instance)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: the vehicle left OFFBOARD on its own (now LAND)"), last
    assert "Failsafe" in last  # the vehicle's STATUSTEXT, quoted
    m = assert_valid_run_dir(out)
    assert m["safety"]["failsafe"]["kind"] == "vehicle" and m["safety"]["failsafe"]["action"] == "land"
    assert 0 < m["samples"] < DROPOUT_FRAMES and m["fly"]["landed"] is True, stderr
