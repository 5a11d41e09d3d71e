"""The firmware controllers on the emulated Crazyflie: step responses, feedforward, watchdog, estimates, gains."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.crazyflie.controllers import CONTROLLERS, get_controller
from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import crazyflie2
from firmware_model.crazyflie.simulator import Simulator, simulate_track
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

RATE = 100.0  # Hz of the test setpoint streams


def _step(controller: str, axis: int, size: float = 0.2, duration: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, duration, 1.0 / RATE)
    pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    pos[1:, axis] += size
    r = simulate_track(None, controller, t, pos, settle_s=2.0)
    return t, r.pos[:, axis] - pos[0, axis]


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
@pytest.mark.parametrize("axis", [0, 2], ids=["x", "z"])
def test_step_of_20_cm_settles_without_oscillation(controller, axis):
    t, y = _step(controller, axis)
    err = y - 0.2
    overshoot = y.max() - 0.2
    assert overshoot < 0.25 * 0.2, f"overshoot {overshoot:.3f} m"
    rise = t[np.argmax(y > 0.9 * 0.2)]
    assert 0.1 < rise < 1.5, f"90% rise at {rise:.2f} s"
    assert np.abs(err[t >= 2.5]).max() < 0.03, "not within 15 % of the step by 2.5 s"
    # 11 % for pid's z: the firmware's slow z integrator (DESIGN.md); 21 mm at 3.5 s in the loop too
    assert np.abs(err[t >= 3.5]).max() < 0.022, "not within 11 % of the step by 3.5 s"
    # No sustained oscillation: few sign changes of the error, and no late swing.
    after = err[t >= rise]
    # (beyond 6 mm: the motors' 8-bit PWM, motors.h, leaves Lee, which has no integrator, a +-5 mm
    # limit cycle; with 16-bit PWM it is gone. The firmware in the loop does the same, issue 13.)
    crossings = np.count_nonzero(np.diff(np.sign(after[np.abs(after) > 6e-3])) != 0)
    assert crossings <= 4
    late = err[t >= 3.0]
    assert late.max() - late.min() < 0.01


def _sine(n_s: float = 6.0, axes: tuple[int, ...] = (0, 2)):
    """Return a 0.8 Hz, 10 cm sine at 30 fps (a kick-like setpoint stream) with its exact derivatives."""
    t = np.arange(0.0, n_s, 1.0 / 30.0)
    w = 2.0 * math.pi * 0.8
    a = 0.1
    pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    vel = np.zeros_like(pos)
    acc = np.zeros_like(pos)
    for ax in axes:
        pos[:, ax] += a * np.sin(w * t)
        vel[:, ax] = a * w * np.cos(w * t)
        acc[:, ax] = -a * w * w * np.sin(w * t)
    return t, pos, vel, acc


def test_pid_ignores_feedforward_like_the_firmware():
    t, pos, vel, acc = _sine()
    plain = simulate_track(None, "pid", t, pos)
    ff = simulate_track(None, "pid", t, pos, vel, acc)
    assert np.array_equal(plain.pos, ff.pos)


@pytest.mark.parametrize("controller, axes", [("mellinger", (0, 2)), ("lee", (2,))])
def test_geometric_controllers_track_a_sine_better_with_feedforward(controller, axes):
    # Lee only in z: its default attitude gains are slow enough (pole near 6.6 rad/s, plus the
    # 72 ms motor lag) that an x sine at 0.8 Hz resonates with or without feedforward.
    t, pos, vel, acc = _sine(axes=axes)
    plain = simulate_track(None, controller, t, pos)
    ff = simulate_track(None, controller, t, pos, vel, acc)
    mse_plain = ((plain.pos - pos) ** 2).mean()
    mse_ff = ((ff.pos - pos) ** 2).mean()
    assert mse_ff < 0.5 * mse_plain


def test_track_result_samples_each_setpoint_instant():
    t = np.array([0.0, 0.5, 1.0])
    r = simulate_track(None, "pid", t, np.tile([0.0, 0.0, 1.0], (3, 1)), settle_s=1.0, settle_tol_m=None)
    assert r.steps == 1000 + 1000  # settle, then up to the last setpoint
    assert r.pos.shape == (3, 3) and r.t is not None and r.wall_s > 0.0


def _tilt_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (x * x + y * y))))


@pytest.mark.parametrize("controller", ["pid", "mellinger"])
def test_watchdog_levels_out_after_500_ms_and_stops_motors_after_2_s(controller):
    sim = Simulator(controller=controller)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    for _ in range(20):
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(100)
    sim.set_setpoint((0.5, 0.0, 1.0))  # the last setpoint: the stream stops here
    sim.step(300)
    assert _tilt_deg(sim.state().quat) > 5.0  # flying toward x = 0.5
    sim.step(500)  # 0.8 s: levelled out for 0.3 s, z held
    s = sim.state()
    assert _tilt_deg(s.quat) < 2.0
    assert s.pos[2] == pytest.approx(1.0, abs=0.05)
    assert sim.armed
    sim.step(1190)  # 1.99 s: still flying
    assert sim.armed and sum(sim.state().motor_thrust) > 0.2
    sim.step(20)  # 2.01 s: motors off, disarmed, falling
    assert not sim.armed
    sim.step(200)
    s = sim.state()
    assert sum(s.motor_thrust) < 0.5 * crazyflie2().mass * crazyflie2().g
    assert s.vel[2] < -0.3


def test_lee_is_stopped_by_the_watchdog_after_2_s():
    sim = Simulator(controller="lee")
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.set_setpoint((0.0, 0.0, 1.0))
    sim.step(1990)
    assert sim.armed and sim.state().pos[2] == pytest.approx(1.0, abs=0.02)
    sim.step(20)
    assert not sim.armed


def test_external_estimate_is_invalid_when_never_given_or_stale():
    sim = Simulator()
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    assert sim.estimate_valid  # internal estimate
    sim.use_external_estimate(True)
    assert not sim.estimate_valid  # nothing arrived yet
    sim.set_external_estimate((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
    assert sim.estimate_valid
    sim.step(500)
    assert sim.estimate_valid
    sim.step(1)
    assert not sim.estimate_valid


def test_controller_flies_on_the_external_estimate_when_it_is_on():
    sim = Simulator(controller="mellinger")
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    for _ in range(300):  # the "mocap" reports the vehicle 10 cm further in x than it is
        s = sim.state()
        sim.set_external_estimate((s.pos[0] + 0.1, s.pos[1], s.pos[2]), s.vel)
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(10)
    assert sim.state().pos[0] == pytest.approx(-0.1, abs=0.02)
    assert sim.estimate().pos[0] == pytest.approx(0.0, abs=0.02)


def _track_with_mocap_stall(controller: str, stall: tuple[float, float], held: bool = False) -> float:
    """Track a 0.5 Hz sweep on the external estimate fed the true pose at 100 Hz, none in ``stall`` (s) (or,
    ``held``, the last pose given again and again: a frozen estimate); return the worst error from 1 s on (m)."""
    sim = Simulator(controller=controller)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    worst, last = 0.0, None
    for k in range(300):
        t = k * 0.01
        ref = (0.3 * math.sin(math.pi * t), 0.0, 1.0 + 0.1 * math.sin(math.pi * t))
        s = sim.state()
        if not stall[0] <= t < stall[1]:
            last = (s.pos, s.vel)
            sim.set_external_estimate(*last)
        elif held:
            sim.set_external_estimate(*last)
        sim.set_setpoint(ref)
        sim.step(10)
        if t >= 1.0:
            worst = max(worst, math.dist(sim.state().pos, ref))
    return worst


@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_a_mocap_stall_under_the_timeout_is_dead_reckoned_not_frozen(controller):
    # CI, 2026-12-23: a starved bridge held the pose still for the controller and the vehicle flew 1 m out of the
    # fence; the onboard filters carry the estimate on with the IMU between fixes
    steady = _track_with_mocap_stall(controller, (9.0, 9.0))
    stalled = _track_with_mocap_stall(controller, (1.0, 1.45))  # 450 ms without a pose: still valid (0.5 s)
    frozen = _track_with_mocap_stall(controller, (1.0, 1.45), held=True)
    assert stalled == pytest.approx(steady, abs=1e-3)
    assert frozen > steady + 0.1  # what the stall did before


def test_between_poses_a_velocity_error_grows_into_the_position_estimate():
    sim = Simulator()
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    s = sim.state()
    sim.set_external_estimate((s.pos[0] + 0.01, s.pos[1], s.pos[2]), (s.vel[0] + 0.1, s.vel[1], s.vel[2]))
    sim.step(201)  # the pose is taken at the first tick, then 200 ms of prediction
    err = np.subtract(sim.estimate().pos, sim.state().pos)
    assert err[0] == pytest.approx(0.01 + 0.1 * 0.2, abs=2e-4) and abs(err[1]) < 1e-9
    assert sim.estimate().vel[0] - sim.state().vel[0] == pytest.approx(0.1, abs=1e-3)  # s.vel was a tick early


def test_estimate_latency_delays_what_the_controller_sees():
    sim = Simulator(estimate=EstimateModel(rate_hz=100.0, latency_s=0.02))
    sim.reset(pos=(0.0, 0.0, 2.0), flying=False)  # free fall: z known analytically
    sim.step(301)  # the controller's last tick ran at t = 0.300
    seen = sim.estimate().pos[2]
    # the newest sample it could see was taken at 0.28 (100 Hz grid, 20 ms old)
    assert seen == pytest.approx(2.0 - 0.5 * 9.81 * 0.28 ** 2, abs=1e-9)


def test_unknown_controller_and_gain_are_refused_by_name():
    with pytest.raises(InputError, match="bogus"):
        get_controller("bogus")
    with pytest.raises(InputError, match="controller"):
        Simulator(controller="bogus")
    sim = Simulator(controller="pid")
    gains = sim.gains()
    assert gains["CF_PID_XY_KP"] == 2.0 and gains["CF_PID_THR_BASE"] == 36000.0
    assert all(len(name) <= 16 for spec in CONTROLLERS.values() for name in (g.name for g in spec.gains))
    sim.set_gain("CF_PID_XY_KP", 1.5)
    assert sim.gains()["CF_PID_XY_KP"] == 1.5
    with pytest.raises(InputError, match="CF_MEL_KP_XY"):
        sim.set_gain("CF_MEL_KP_XY", 1.0)


def test_vehicle_overrides_apply_and_unknown_or_bad_keys_name_the_field():
    p = crazyflie2().with_overrides({"mass": 0.027, "drag_xy": 0.01})
    assert p.mass == 0.027 and p.drag_xy == 0.01
    assert p.thrust_to_weight == pytest.approx(4.0 * p.max_thrust_per_motor / (0.027 * 9.81))
    assert p.max_thrust_per_motor == pytest.approx(0.1910, abs=2e-4)  # 2.1+ propellers at 3.7 V
    with pytest.raises(InputError, match=r"\[vehicle\]\.mas\b"):
        crazyflie2().with_overrides({"mas": 0.03})
    with pytest.raises(InputError, match=r"\[vehicle\]\.mass"):
        crazyflie2().with_overrides({"mass": -1.0})
    with pytest.raises(InputError, match=r"\[vehicle\]\.drag_xy"):
        crazyflie2().with_overrides({"drag_xy": 1e6})
    with pytest.raises(InputError, match=r"lab\.toml \[vehicle\]\.motor_tau"):
        crazyflie2().with_overrides({"motor_tau": "slow"}, where="lab.toml [vehicle]")
    assert 65.0 < crazyflie2().max_tilt_deg < 70.0  # T/W 2.7 with the battery's ceiling, not THRUST_MAX


def test_external_position_without_velocity_gets_a_finite_difference_velocity():
    sim = Simulator()
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    sim.set_external_estimate((0.0, 0.0, 1.0), t=0.0)
    sim.set_external_estimate((0.01, 0.0, 1.0), t=0.01)
    sim.step(1)
    assert sim.estimate().vel == pytest.approx((1.0, 0.0, 0.0))


def test_estimate_noise_has_the_configured_spread():
    sim = Simulator(estimate=EstimateModel(pos_noise_m=0.002), seed=3)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    err = []
    for _ in range(400):
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(5)
        err.append(np.subtract(sim.estimate().pos, sim.state().pos))
    assert np.std(np.array(err)) == pytest.approx(0.002, rel=0.15)


def test_estimate_model_table_refuses_unknown_keys_by_name():
    m = EstimateModel.from_mapping({"latency_s": 0.02, "rate_hz": 100})
    assert m.latency_s == 0.02 and m.rate_hz == 100.0
    with pytest.raises(InputError, match=r"\[estimate\]\.lag"):
        EstimateModel.from_mapping({"lag": 0.02})
    with pytest.raises(InputError, match="latency_s"):
        EstimateModel(latency_s=-1.0)
    assert EstimateModel.mocap_radio().latency_s == pytest.approx(0.018)


@pytest.mark.parametrize("controller", sorted(CONTROLLERS))
def test_yaw_setpoint_is_reached_with_the_firmware_sign_conventions(controller):
    sim = Simulator(controller=controller)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    for _ in range(300):
        sim.set_setpoint((0.1, 0.1, 1.0), yaw=0.5)
        sim.step(10)
    w, x, y, z = sim.state().quat
    assert math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) == pytest.approx(0.5, abs=0.03)
    # 11 mm for mellinger (8 mm low in z after the yaw turn), the same with the firmware in the loop
    assert np.linalg.norm(np.subtract(sim.state().pos, (0.1, 0.1, 1.0))) < 0.012


@pytest.mark.parametrize("controller", ["pid", "mellinger"])
def test_batch_track_equals_stepping_the_simulator_by_hand(controller):
    t, pos, vel, acc = _sine(n_s=1.5)
    batch = simulate_track(None, controller, t, pos, vel, acc, settle_s=0.5, settle_tol_m=None)  # exactly 0.5 s
    sim = Simulator(controller=controller)
    sim.reset(pos=tuple(pos[0]), flying=True)
    for _ in range(500):
        sim.set_setpoint(tuple(pos[0]))
        sim.step(1)
    start = round(sim.t * 1000)
    seen = []
    for k in range(t.size):
        sim.set_setpoint(tuple(pos[k]), tuple(vel[k]), tuple(acc[k]))
        seen.append(sim.state().pos)
        if k + 1 < t.size:
            sim.step(start + int(np.rint((t[k + 1] - t[0]) * 1000)) - round(sim.t * 1000))
    assert np.array_equal(np.array(seen), batch.pos)
