"""The names cflib's examples and cfclient use: the Kalman group's variances, stabilizer.estimator, motor.m1..m4.

firmware_model.crtp.kalman_covariance is checked against the firmware's numbers (initial variances,
MAX_COVARIANCE, process noise per 1 ms loop) and against a textbook Kalman filter's covariance in
numpy; the vehicle's log variables against the simulator they are meant to show.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from firmware_model.crtp.kalman_covariance import KalmanCovariance
from firmware_model.crtp.names import log_vars
from firmware_model.crtp.packet import PORT_PARAM, PORT_SETPOINT_GENERIC, Packet
from firmware_model.crtp.vehicle import TICK_S, CrtpVehicle


def _var(v: CrtpVehicle, name: str) -> float:
    return next(lv.get() for lv in log_vars(v) if f"{lv.group}.{lv.name}" == name)


@pytest.mark.unit
def test_reset_gives_the_firmware_initial_variances_bounded_by_max_covariance():
    c = KalmanCovariance()
    # stdDevInitialPosition_xy 100 m squared is 1e4, bounded to MAX_COVARIANCE 100; z 1 m; velocity 0.01 m/s
    assert [c.var_pos(i) for i in range(3)] == [100.0, 100.0, 1.0]
    assert [c.var_vel(i) for i in range(3)] == pytest.approx([1e-4] * 3)


@pytest.mark.unit
def test_process_noise_is_added_per_millisecond_loop():
    c = KalmanCovariance()
    c.advance(1.0)  # no measurement: 1000 loops of (0.5 m/s^2 * 1 ms)^2 on vx, (1.0 * 1 ms)^2 on vz
    assert c.var_vel(0) == pytest.approx(1e-4 + 1000 * (0.5e-3) ** 2)
    assert c.var_vel(2) == pytest.approx(1e-4 + 1000 * (1e-3) ** 2)


@pytest.mark.unit
def test_position_update_matches_a_textbook_kalman_filter():
    c = KalmanCovariance()
    p = np.diag([100.0, 1e-4])
    a = np.array([[1.0, 0.01], [0.0, 1.0]])
    h, r = np.array([[1.0, 0.0]]), 0.01 ** 2
    for k in range(500):  # 1 ms loops: predict every 10th (first), then process noise; a measurement every 10 ms
        c.advance(0.001)
        if k % 10 == 0:
            p = a @ p @ a.T
        p = p + np.diag([(0.5 * 1e-3 * 1e-3) ** 2, (0.5e-3) ** 2])
        p[0, 0], p[1, 1] = min(max(p[0, 0], 1e-6), 100.0), min(max(p[1, 1], 1e-6), 100.0)
        if k % 10 == 9:
            c.update_position()
            k_gain = p @ h.T / (h @ p @ h.T + r)
            ikh = np.eye(2) - k_gain @ h
            p = ikh @ p @ ikh.T + k_gain * r @ k_gain.T
            p[0, 0], p[1, 1] = min(max(p[0, 0], 1e-6), 100.0), min(max(p[1, 1], 1e-6), 100.0)
    assert c.p[0] == pytest.approx([p[0, 0], p[0, 1], p[1, 1]], rel=1e-9)


@pytest.mark.unit
def test_the_variances_settle_as_cflibs_reset_estimator_waits_for():
    # cflib.utils.reset_estimator: ten samples 500 ms apart whose spread is below 0.001 on varPX, varPY, varPZ
    c = KalmanCovariance()
    samples = []
    for _ in range(10):
        for _ in range(100):
            c.advance(TICK_S)
            c.update_position()
        samples.append([c.var_vel(i) for i in range(3)])
    spread = np.ptp(np.array(samples), axis=0)
    assert (spread < 0.001).all() and (np.array(samples[-1]) < 1e-2).all(), samples[-1]
    assert c.var_pos(0) < 1e-4  # a few mm of standard deviation under mocap, from 10 m


@pytest.mark.sim
def test_vehicle_logs_motor_commands_and_the_kalman_state_it_flies_on():
    v = CrtpVehicle()
    sp = struct.pack("<Bffff", 7, 0.0, 0.0, 0.4, 0.0)  # generic commander: position (x, y, z, yaw)
    for _ in range(int(3.0 / TICK_S)):
        v.handle(Packet(PORT_SETPOINT_GENERIC, 0, sp))
        v.sim.step(int(TICK_S * 1000))
        v.tick()
    est = v.sim.estimate()
    assert _var(v, "kalman.stateZ") == pytest.approx(est.pos[2], abs=1e-9)
    assert abs(_var(v, "kalman.stateZ") - 0.4) < 0.05  # pid still settling 3 s after leaving the floor
    motors = [_var(v, f"motor.m{i}") for i in range(1, 5)]
    assert motors == list(v.sim.motor_ratios())
    assert all(20000 < m < 60000 for m in motors), motors  # hovering: a Crazyflie 2.1 near 60 % of full
    assert _var(v, "kalman.varPX") < 1e-2


@pytest.mark.sim
def test_estimator_write_of_another_type_keeps_kalman_and_says_so():
    v = CrtpVehicle()
    ident = v.params.toc.ids["stabilizer.estimator"]
    reply = v.params.handle(Packet(PORT_PARAM, 2, struct.pack("<HB", ident, 1)))  # complementary
    assert reply[0].data == struct.pack("<HB", ident, 2)
    assert v.console == ["ESTIMATOR: type 1 is not modelled, keeping Kalman (2)\n"]
    ident = v.params.toc.ids["kalman.resetEstimation"]
    v.covariance.advance(1.0)
    v.params.handle(Packet(PORT_PARAM, 2, struct.pack("<HB", ident, 1)))
    assert v.covariance.var_pos(0) == 100.0  # reset to the initial variances


@pytest.mark.sim
def test_controller_group_is_pids_own_and_keeps_its_last_values_under_another_controller():
    v = CrtpVehicle()
    sp = struct.pack("<Bffff", 7, 0.0, 0.0, 0.4, 0.0)
    for _ in range(int(4.0 / TICK_S)):
        v.handle(Packet(PORT_SETPOINT_GENERIC, 0, sp))
        v.sim.step(int(TICK_S * 1000))
        v.tick()
    names = ("cmd_thrust", "cmd_roll", "actuatorThrust", "accelz", "roll", "pitchRate", "r_yaw")
    got = {n: _var(v, f"controller.{n}") for n in names}
    assert got["cmd_thrust"] == v.sim.control_output()[0] == got["actuatorThrust"] > 30000  # hovering
    assert abs(got["accelz"] - 1.0) < 0.05  # the rotors hold the weight: 1 g along the body axis
    assert abs(got["roll"]) < 1.0 and abs(got["pitchRate"]) < 5.0  # deg, deg/s: level
    v.set_controller_type(2)  # mellinger: controller_pid's statics stay as they were
    for _ in range(int(1.0 / TICK_S)):
        v.handle(Packet(PORT_SETPOINT_GENERIC, 0, sp))
        v.sim.step(int(TICK_S * 1000))
        v.tick()
    assert {n: _var(v, f"controller.{n}") for n in names} == got
