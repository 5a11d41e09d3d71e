"""Flying the emulated Crazyflie through its CRTP face with unmodified cflib: high-level commander, MotionCommander."""

from __future__ import annotations

import time

import pytest
from crtp_support import connect, crtp_server

pytestmark = pytest.mark.integration

SPEED = 5.0


def _wait(v, vehicle_s: float) -> None:
    end = v.t + vehicle_s
    deadline = time.monotonic() + vehicle_s / SPEED * 4 + 2.0
    while v.t < end and time.monotonic() < deadline:
        time.sleep(0.01)


def test_high_level_takeoff_hover_land(instance, tmp_path):
    with crtp_server(instance, speed=SPEED) as server:
        v = server.vehicle
        scf = connect(f"udp://127.0.0.1:{19850 + instance}", str(tmp_path))
        try:
            hl = scf.cf.high_level_commander
            scf.cf.supervisor.send_arming_request(True)
            hl.takeoff(0.5, 2.0)
            _wait(v, 3.0)
            z = [v.sim.state().pos[2]]
            for _ in range(10):  # hover 2 s
                _wait(v, 0.2)
                z.append(v.sim.state().pos[2])
            assert v.supervisor.state == "Flying"
            assert all(abs(zi - 0.5) < 0.05 for zi in z), z
            hl.go_to(0.3, 0.0, 0.5, 0.0, 1.5)
            _wait(v, 2.5)
            assert abs(v.sim.state().pos[0] - 0.3) < 0.05
            hl.land(0.0, 2.0)
            _wait(v, 2.5)
            assert v.sim.state().pos[2] < 0.03
            assert not v.sim.armed  # the finished landing idles the planner: motors off
            _wait(v, 2.5)
            assert v.supervisor.state == "Landed"
        finally:
            scf.close_link()


def test_stale_low_level_setpoints_lock_the_supervisor(instance, tmp_path):
    with crtp_server(instance, speed=SPEED) as server:
        v = server.vehicle
        scf = connect(f"udp://127.0.0.1:{19850 + instance}", str(tmp_path))
        try:
            cmd = scf.cf.commander
            for _ in range(20):
                cmd.send_position_setpoint(0.0, 0.0, 0.4, 0.0)
                time.sleep(0.02)
            _wait(v, 1.5)
            assert v.supervisor.state in ("Flying", "WarningLevelOut")
            _wait(v, 2.5)  # no setpoint for > 2 s while flying
            assert v.supervisor.state == "Locked" and not v.sim.armed
            cmd.send_position_setpoint(0.0, 0.0, 0.4, 0.0)
            _wait(v, 0.5)
            assert not v.sim.armed  # locked for good, as the firmware until reboot
        finally:
            scf.close_link()


def test_motion_commander_script(instance, tmp_path):
    """cflib's examples/step-by-step/sbs_motion_commander.py move_linear_simple, with shorter moves (speed 1: its
    timing is wall-clock)."""
    from cflib.positioning.motion_commander import MotionCommander

    with crtp_server(instance, speed=1.0) as server:
        v = server.vehicle
        scf = connect(f"udp://127.0.0.1:{19850 + instance}", str(tmp_path))
        try:
            scf.cf.supervisor.send_arming_request(True)
            mc = MotionCommander(scf, default_height=0.3)
            mc.take_off(velocity=0.6)
            time.sleep(1.5)
            assert abs(v.sim.state().pos[2] - 0.3) < 0.08
            mc.forward(0.3, velocity=0.6)
            time.sleep(0.5)
            x_fwd = v.sim.state().pos[0]
            mc.turn_left(180, rate=360)
            mc.forward(0.3, velocity=0.6)
            time.sleep(0.5)
            x_back = v.sim.state().pos[0]
            mc.land(velocity=0.6)
            time.sleep(0.5)
        finally:
            scf.close_link()
        assert 0.2 < x_fwd < 0.4, x_fwd
        assert abs(x_back) < 0.1, x_back  # turned round and came back
        assert v.sim.state().pos[2] < 0.05
