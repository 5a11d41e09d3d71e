"""Issue 21 item 2: the Crazyflie paths honour the lab's fence, as the emulated PX4-like vehicle does.

Before: `hil gateway --profile lab.toml` built its vehicle without the fence, so MAVLink setpoints
flew the Crazyflie to x = 5 m inside a +-1 m fence; `hil emulate --face crtp --profile` ignored
the fence too (a cflib position setpoint at x = 5 m was flown).
"""

from __future__ import annotations

import contextlib
import math
import os
import subprocess
import time

import pytest
from crtp_support import connect, crtp_server

os.environ.setdefault("MAVLINK20", "1")
from emulate_harness import command, send_setpoint, set_mode  # noqa: E402

from firmware_model.px4.geofence import FenceBox  # noqa: E402
from firmware_model.wire.px4 import Px4Mode  # noqa: E402
from firmware_model.wire.ready import EMULATE_READY, GATEWAY_READY
from hil.fly.children import emulator_argv, gateway_argv

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]
LAB = "[fence]\nmin = [-1.0, -1.0, 0.2]\nmax = [1.0, 1.0, 2.0]\n"


@contextlib.contextmanager
def _offboard_behind_the_gateway(instance: int, tmp_path):
    """An unfenced Crazyflie behind `hil gateway --profile LAB`, armed, taken off to 1 m and in OFFBOARD over
    MAVLink; yield (the MAVLink connection, the emulated Crazyflie, the STATUSTEXTs so far, a drain())."""
    from pymavlink import mavutil

    M = mavutil.mavlink
    prof = tmp_path / "lab.toml"
    prof.write_text(LAB)
    with crtp_server(instance) as server:  # the Crazyflie itself unfenced: only the gateway's fence can hold
        v = server.vehicle
        gw = subprocess.Popen(gateway_argv(crazyflie=f"udp://127.0.0.1:{19850 + instance}", instance=instance,
                                           profile=str(prof), extra=["--cache", str(tmp_path)]),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert gw.stdout.readline().startswith(GATEWAY_READY)
            conn = mavutil.mavlink_connection(f"udpin:0.0.0.0:{14540 + instance}")
            conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
            assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
            texts: list[str] = []

            def drain() -> None:
                while (m := conn.recv_match(blocking=False)) is not None:
                    if m.get_type() == "STATUSTEXT":
                        texts.append(m.text)

            end = time.monotonic() + 10.0
            while time.monotonic() < end and v.sim.state().pos[2] < 0.9:
                time.sleep(0.05)
                drain()
            for _ in range(10):
                send_setpoint(conn, 0.0, 0.0, -1.0)
                time.sleep(0.02)
            assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
            yield conn, v, texts, drain
            conn.close()
        finally:
            gw.terminate()
            gw.wait(20)


def test_gateway_profile_fence_refuses_a_setpoint_outside_over_mavlink(instance, tmp_path):
    with _offboard_behind_the_gateway(instance, tmp_path) as (conn, v, texts, drain):
        for _ in range(100):  # 2 s of setpoints at x = 5 m north
            send_setpoint(conn, 5.0, 0.0, -1.0)
            time.sleep(0.02)
            drain()
        assert any("geofence: setpoint refused: y = 5.00 m" in t for t in texts), texts  # north is lab y
        pos = v.sim.state().pos
        assert abs(pos[0]) < 0.3 and abs(pos[1]) < 0.3, pos  # the Crazyflie never went for 5 m


def _console(scf) -> list[str]:
    """Return the list the Crazyflie's console text (CRTP port 0, cflib's receivedChar) is appended to."""
    text: list[str] = []
    scf.cf.console.receivedChar.add_callback(text.append)
    return text


def test_crtp_face_fence_holds_instead_of_flying_a_cflib_setpoint_outside(instance, tmp_path):
    with crtp_server(instance, speed=5.0, fence=FenceBox((-1.0, -1.0, 0.2), (1.0, 1.0, 2.0))) as server:
        v = server.vehicle
        scf = connect(f"udp://127.0.0.1:{19850 + instance}", str(tmp_path))
        console = _console(scf)
        try:
            scf.cf.supervisor.send_arming_request(True)
            scf.cf.high_level_commander.takeoff(1.0, 2.0)
            time.sleep(1.0)  # 5 vehicle s
            cmd = scf.cf.commander
            for _ in range(100):  # 10 vehicle s of low-level setpoints at x = 5 m
                cmd.send_position_setpoint(5.0, 0.0, 1.0, 0.0)
                time.sleep(0.02)
            pos = v.sim.state().pos
            assert abs(pos[0]) < 0.3 and abs(pos[2] - 1.0) < 0.2, pos  # held where it was, in the air
            assert "GEOFENCE: target refused: x = 5.00 m outside the lab fence" in "".join(console)
        finally:
            scf.close_link()


def test_hil_emulate_face_crtp_profile_fence_refuses_a_takeoff_through_the_ceiling(instance, tmp_path):
    prof = tmp_path / "lab.toml"
    prof.write_text(LAB.replace("[1.0, 1.0, 2.0]", "[1.0, 1.0, 1.5]"))
    emu = subprocess.Popen(emulator_argv(face="crtp", instance=instance, speed=5.0, profile=str(prof)),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert emu.stdout.readline().startswith(EMULATE_READY)
        scf = connect(f"udp://127.0.0.1:{19850 + instance}", str(tmp_path))
        console = _console(scf)
        try:
            scf.cf.supervisor.send_arming_request(True)
            scf.cf.high_level_commander.takeoff(3.0, 4.0)  # through the profile's 1.5 m ceiling
            end = time.monotonic() + 3.0
            while time.monotonic() < end and "holding" not in "".join(console):
                time.sleep(0.05)
            assert "GEOFENCE: target refused: z = 1.5" in "".join(console)
            assert "above the lab fence's 1.5 m; holding" in "".join(console)
        finally:
            scf.close_link()
    finally:
        emu.terminate()
        emu.wait(20)


def _send_goto(conn, n: float, e: float, d: float, duration_s: float) -> None:
    """One goTo over MAVLink: SET_POSITION_TARGET_LOCAL_NED, TYPEMASK_GOTO_POSITION, its duration in yaw_rate."""
    from firmware_model.wire.mavlink import TYPEMASK_GOTO_POSITION

    conn.mav.set_position_target_local_ned_send(0, conn.target_system, 1, 1, TYPEMASK_GOTO_POSITION,
                                                n, e, d, 0, 0, 0, 0, 0, 0, 0.0, duration_s)


def test_gateway_flies_a_goto_as_a_high_level_go_to_and_refuses_one_outside_the_fence(instance, tmp_path):
    with _offboard_behind_the_gateway(instance, tmp_path) as (conn, v, texts, drain):
        for _ in range(40):  # 1.2 s of goTos to 0.4 m east (lab x), each 0.2 s long
            _send_goto(conn, 0.0, 0.4, -1.0, 0.2)
            time.sleep(0.03)
            drain()
        assert v.high_level.state == "flying" and v.high_level.last_goal is not None
        assert v.high_level.last_goal.pos[0] == pytest.approx(0.4, abs=1e-3)  # the planner flies to the goal
        assert v.sim.state().pos[0] == pytest.approx(0.4, abs=0.05)
        for _ in range(40):  # goals 5 m north: outside the fence, each refused as a setpoint is
            _send_goto(conn, 5.0, 0.4, -1.0, 0.2)
            time.sleep(0.03)
            drain()
        assert any("geofence: setpoint refused: y = 5.00 m" in t for t in texts), texts
        pos = v.sim.state().pos
        assert abs(pos[1]) < 0.1 and pos[0] == pytest.approx(0.4, abs=0.05), pos  # never went for it
