"""Rigid-body physics of the emulated Crazyflie: hover, free fall, torque, mixer, motors, floor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.crazyflie.dynamics import X_LANDED, X_PZ, X_QW, X_R1, X_SIZE, X_VZ, X_WX, X_WY, X_WZ, dynamics_step
from firmware_model.crazyflie.mixer import (
    CTL_MODE,
    CTL_PITCH,
    CTL_ROLL,
    CTL_SIZE,
    CTL_THRUST,
    CTL_YAW,
    cap,
    distribute,
    pwm_to_thrust,
)
from firmware_model.crazyflie.params import PWM_MAX, crazyflie2
from firmware_model.crazyflie.simulator import Simulator

pytestmark = pytest.mark.unit

P = crazyflie2()
PA = P.to_array()


def _hover_state(z: float = 1.0) -> np.ndarray:
    x = np.zeros(X_SIZE)
    x[X_PZ] = z
    x[X_QW] = 1.0
    x[X_R1:X_R1 + 4] = math.sqrt(P.mass * P.g / 4.0 / P.k_f)
    return x


def test_hover_thrust_equal_to_weight_holds_position_for_10_s():
    x = _hover_state()
    f = np.full(4, P.mass * P.g / 4.0)
    for _ in range(10_000):
        dynamics_step(x, PA, f, 0.001)
    assert abs(x[X_PZ] - 1.0) < 1e-9
    assert abs(x[X_VZ]) < 1e-9


def test_hover_under_pid_needs_thrust_mg_and_does_not_drift():
    sim = Simulator(controller="pid")
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    for _ in range(30):  # 3 s to let the integrators take the thrustBase offset
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(100)
    start = sim.state().pos
    for _ in range(100):  # then 10 s
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(100)
    s = sim.state()
    assert sum(s.motor_thrust) == pytest.approx(P.mass * P.g, rel=0.01)
    assert np.linalg.norm(np.subtract(s.pos, start)) < 0.003
    assert np.linalg.norm(np.subtract(s.pos, (0.0, 0.0, 1.0))) < 0.003


def test_free_fall_with_motors_off_is_z0_minus_g_t2_over_2_until_the_floor():
    sim = Simulator()
    sim.reset(pos=(0.0, 0.0, 2.0), flying=False)  # in the air, disarmed: motors off
    sim.step(500)
    assert sim.state().pos[2] == pytest.approx(2.0 - 0.5 * P.g * 0.5 ** 2, abs=1e-9)
    assert sim.state().vel[2] == pytest.approx(-P.g * 0.5, abs=1e-9)
    sim.step(500)  # the floor is reached at t = sqrt(2 * 2 / g) = 0.64 s
    s = sim.state()
    assert s.pos[2] == 0.0 and s.vel == (0.0, 0.0, 0.0) and s.landed


def test_roll_and_yaw_torques_accelerate_through_the_inertia():
    x = _hover_state()
    w0 = x[X_R1]
    f0 = P.k_f * w0 * w0
    df = 0.002  # N: M3, M4 (left) up, M1, M2 (right) down -> positive roll torque
    for i, sign in enumerate((-1.0, -1.0, 1.0, 1.0)):
        x[X_R1 + i] = math.sqrt((f0 + sign * df) / P.k_f)
    dynamics_step(x, PA, np.full(4, f0), 0.001)
    tau_x = P.arm_length / math.sqrt(2.0) * 4.0 * df
    assert x[X_WX] / 0.001 == pytest.approx(tau_x / P.ixx, rel=1e-9)
    assert abs(x[X_WY]) < 1e-12 and abs(x[X_WZ]) < 1e-12

    x = _hover_state()
    for i, sign in enumerate((-1.0, 1.0, -1.0, 1.0)):  # M2, M4 up: positive yaw torque
        x[X_R1 + i] = math.sqrt((f0 + sign * df) / P.k_f)
    dynamics_step(x, PA, np.full(4, f0), 0.001)
    assert x[X_WZ] / 0.001 == pytest.approx(P.thrust_to_torque * 4.0 * df / P.izz, rel=1e-9)
    assert abs(x[X_WX]) < 1e-12 and abs(x[X_WY]) < 1e-12


def test_motor_lag_is_first_order_with_tau_up_and_tau_down():
    for f1, tau in ((0.1, P.motor_tau), (0.03, P.motor_tau_down)):
        x = _hover_state()
        w0 = x[X_R1]
        w1 = math.sqrt(f1 / P.k_f)
        n = int(round(tau / 0.001))
        for _ in range(n):
            dynamics_step(x, PA, np.full(4, f1), 0.001)
        assert (x[X_R1] - w0) / (w1 - w0) == pytest.approx(1.0 - math.exp(-n * 0.001 / tau), abs=1e-3)


def test_mixer_cap_lowers_all_motors_to_keep_the_attitude_difference():
    ctl = np.zeros(CTL_SIZE)
    ctl[CTL_MODE], ctl[CTL_THRUST], ctl[CTL_ROLL] = 0.0, 65000.0, 4000.0
    pwm = np.zeros(4)
    distribute(ctl, PA, pwm)
    assert list(pwm) == [63000.0, 63000.0, 67000.0, 67000.0]
    assert cap(pwm)
    assert pwm.max() == PWM_MAX
    assert pwm[2] - pwm[0] == 4000.0  # the roll command survives, the collective gives way
    ctl[CTL_THRUST], ctl[CTL_ROLL], ctl[CTL_PITCH], ctl[CTL_YAW] = 1000.0, 0.0, 6000.0, 0.0
    distribute(ctl, PA, pwm)
    assert not cap(pwm)
    assert list(pwm) == [4000.0, 0.0, 0.0, 4000.0]  # negative motors floored at idle (0)


def test_motor_thrust_follows_the_8_bit_duty_and_the_battery():
    f = np.zeros(4)
    pwm_to_thrust(np.array([PWM_MAX, 0.5 * PWM_MAX, 1000.0, 0.0]), PA, f)
    assert f[0] == pytest.approx(P.max_thrust_per_motor)  # the battery's ceiling: 0.19 N at 3.7 V
    assert f[0] == pytest.approx(0.1910, abs=2e-4)  # duty 255/256 of the VMOTOR2THRUST fit at 3.7 V
    v_half = P.battery_voltage * (32767 >> 8 << 8) / PWM_MAX  # motors.h: 8-bit duty
    assert f[1] == pytest.approx(P.motor_thrust_at(v_half))
    assert f[2] == 0.0 and f[3] == 0.0  # 1000 >> 8 = 3 counts: the motor does not spin up
    g = np.zeros(4)
    pwm_to_thrust(np.array([32767.0, 32768.0 + 255.0, 32768.0 + 256.0, 32768.0]), PA, g)
    assert g[1] == g[3] != g[2]  # one 8-bit step is 256 ratio counts
    low = P.with_overrides({"battery_voltage": 3.0})
    assert low.max_thrust_per_motor == pytest.approx(0.112, abs=1e-3)  # the firmware's ceiling at 3.0 V


def test_vehicle_rests_on_the_floor_then_takes_off():
    sim = Simulator(controller="pid")
    sim.reset(pos=(0.3, -0.2, 0.0), flying=False)
    sim.arm()
    sim.step(1000)  # armed, no setpoint: motors stay off, nothing falls through
    s = sim.state()
    assert s.landed and s.pos == (0.3, -0.2, 0.0) and sum(s.motor_thrust) == 0.0
    top = 0.0
    for _ in range(80):  # the firmware PID's integrators wind up during the climb: a few cm over, then back
        sim.set_setpoint((0.3, -0.2, 0.5))
        sim.step(100)
        top = max(top, sim.state().pos[2])
    s = sim.state()
    assert not s.landed
    assert top < 0.6
    assert s.pos[2] == pytest.approx(0.5, abs=0.03)
    assert math.hypot(s.pos[0] - 0.3, s.pos[1] + 0.2) < 0.02


def test_landing_on_the_floor_stops_without_bounce():
    x = _hover_state(z=0.01)
    for _ in range(1000):
        dynamics_step(x, PA, np.zeros(4), 0.001)
    assert x[X_PZ] == 0.0 and x[X_VZ] == 0.0 and x[X_LANDED] == 1.0


def test_linear_drag_decelerates_along_the_body_axes():
    p = crazyflie2().with_overrides({"drag_xy": 0.01}).to_array()
    x = _hover_state()
    x[3] = 1.0  # vx = 1 m/s, level: body x = lab x
    dynamics_step(x, p, np.full(4, P.mass * P.g / 4.0), 0.001)
    assert (x[3] - 1.0) / 0.001 == pytest.approx(-0.01 / P.mass, rel=1e-9)
