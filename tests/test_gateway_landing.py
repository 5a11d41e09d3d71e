"""`hil gateway` landing and stopping on the emulated Crazyflie: no locked supervisor, no fall on a signal."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from emulate_harness import command
from gateway_support import FALL_MPS, M, disarmed, gateway, moving_target_host, take_off, touchdown_speed, until

from firmware_model.wire.ports import ports

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_a_second_session_arms_after_a_landing_without_a_power_cycle(instance, tmp_path):
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        v = server.vehicle
        take_off(conn, v)
        assert command(conn, M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
        assert touchdown_speed(v, 10.0) < FALL_MPS
        assert disarmed(conn, 10.0)
        time.sleep(3.0)  # the stop setpoint of the disarm used to age past the 2 s watchdog here
        assert v.supervisor.state != "Locked", v.supervisor.transitions[-4:]
        take_off(conn, v)  # the next session: arms and flies
        assert v.supervisor.state == "Flying"


def test_a_locked_crazyflie_is_refused_at_arming_with_its_reason(instance, tmp_path):
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        server.vehicle.supervisor.estop_requested = True  # ExceptFreeFall -> Locked, until a power cycle
        time.sleep(0.3)
        conn.mav.command_long_send(conn.target_system, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        texts, ack, end = [], None, time.monotonic() + 3.0
        while ack is None and time.monotonic() < end:
            m = conn.recv_match(type=["STATUSTEXT", "COMMAND_ACK"], blocking=True, timeout=0.1)
            if m is not None and m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            elif m is not None and m.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                ack = m.result
        assert ack == M.MAV_RESULT_DENIED  # before: ACCEPTED, then disarmed when the supervisor's answer came
        said = "".join(texts)  # one STATUSTEXT in 50-character chunks
        assert "Arming denied: Crazyflie refused to arm: supervisor locked" in said, texts


def test_fly_names_the_locked_supervisor_when_it_cannot_arm(instance, tmp_path):
    # before: "arming confirmed in the heartbeat: not within 10 s", the reason only in the tlog
    with gateway(instance, str(tmp_path), listen=False) as (server, gw, _):
        server.vehicle.supervisor.estop_requested = True
        r = subprocess.run([sys.executable, "-m", "hil", "fly", "S2-T4", "--vehicle",
                            f"udpin:127.0.0.1:{ports(instance).api_target}", "--out", str(tmp_path / "run")],
                           capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr[-1500:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert errors and "supervisor locked" in errors[-1], r.stderr[-1500:]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_gateway_in_flight_lands_before_it_stops(instance, tmp_path, sig):
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        v = server.vehicle
        take_off(conn, v)
        gw.send_signal(sig)
        speed = touchdown_speed(v, 10.0)
        assert gw.wait(15) == 0
        assert speed < FALL_MPS, speed
        assert "landing" in gw.stderr.read()
        time.sleep(2.5)
        assert v.supervisor.state != "Locked", v.supervisor.transitions[-4:]


def test_a_signal_in_the_middle_of_a_trajectory_lands_without_a_drop(instance, tmp_path):
    # the soak's mid-flight stops touched down at 0.55-0.65 m/s: after a moving trajectory the controller trailed
    # the landing plan by 1-2 cm where the finished plan stopped the motors
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        v = server.vehicle
        take_off(conn, v)
        with moving_target_host(conn, 0.4, 0.3, 0.3):
            time.sleep(4.0)
            gw.send_signal(signal.SIGTERM)
            speed = touchdown_speed(v, 15.0)
        assert speed < FALL_MPS, speed
        assert gw.wait(15) == 0


def test_a_second_signal_stops_the_motors_at_once(instance, tmp_path):
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        v = server.vehicle
        take_off(conn, v)
        gw.send_signal(signal.SIGTERM)
        time.sleep(0.3)
        gw.send_signal(signal.SIGTERM)
        until(lambda: not v.sim.armed, 3.0, "the motors still run after a second signal")
        assert v.sim.state().pos[2] > 0.5  # stopped in the air: asked for twice
        assert gw.wait(5) == 0
