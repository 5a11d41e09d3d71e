"""Issue 13 beyond the golden vectors: vehicle variants, the [estimate] delays, the link latency, level-out, the cap."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model.crazyflie.commander import (
    K_ARMED,
    K_HAVE_SP,
    K_SIZE,
    MODE_LEVEL,
    SP_AX,
    SP_MODE,
    SP_SIZE,
    SP_STAMP,
    SP_VX,
    effective_setpoint,
)
from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import VARIANTS, crazyflie2, variant
from firmware_model.crazyflie.simulator import Simulator, simulate_track
from hil.cli import main as hil_main
from safety.profile import profile_from_mapping
from trajectories.errors import InputError

pytestmark = pytest.mark.unit


def test_variants_carry_their_builds_constants_and_the_default_is_the_firmware_default():
    assert crazyflie2() == VARIANTS["cf2.1+"]
    assert VARIANTS["cf2.1+"].thrust_to_torque == pytest.approx(0.0069928948992470565)
    assert VARIANTS["cf2.1"].thrust_to_torque == pytest.approx(0.007350862856566459)
    assert VARIANTS["cf2.0"].thrust_to_torque == pytest.approx(0.005964552) and VARIANTS["cf2.0"].mass == 0.027
    assert VARIANTS["cf2.1"].vmotor2thrust3 == VARIANTS["cf2.0"].vmotor2thrust3 != VARIANTS["cf2.1+"].vmotor2thrust3
    p = crazyflie2().with_overrides({"model": "cf2.0", "mass": 0.030})
    assert p.mass == 0.030 and p.thrust_to_torque == pytest.approx(0.005964552)
    with pytest.raises(InputError, match=r"\[vehicle\]\.model: unknown vehicle model 'cf3'"):
        variant("cf3")


def test_profile_tables_vehicle_model_and_estimate_are_kept_for_firmware_model():
    prof = profile_from_mapping({"vehicle": {"model": "cf2.1"}, "estimate": {"rate_hz": 100, "link_latency_s": 0.02}})
    assert prof.vehicle["model"] == "cf2.1" and prof.estimate["link_latency_s"] == 0.02
    with pytest.raises(InputError, match=r"\[vehicle\] model: must be a string"):
        profile_from_mapping({"vehicle": {"model": 2.1}})
    with pytest.raises(InputError, match=r"\[estimate\] rate_hz: must be a number"):
        profile_from_mapping({"estimate": {"rate_hz": "fast"}})
    with pytest.raises(InputError, match=r"estimate\.dropout"):
        EstimateModel(dropout=1.0)


@pytest.mark.parametrize("body, expected", [
    ('[vehicle]\nmodel = "cf3"\n', r"lab\.toml: \[vehicle\]\.model: unknown vehicle model 'cf3'"),
    ("[estimate]\nlatency = 0.02\n", r"lab\.toml: \[estimate\]\.latency: unknown estimate parameter"),
    ("[estimate]\nlink_latency_s = 5.0\n", r"link_latency_s: must be in \[0, 1\] s"),
])
def test_hil_simulate_refuses_a_bad_vehicle_or_estimate_table_with_exit_2(tmp_path, capsys, body, expected):
    lab = tmp_path / "lab.toml"
    lab.write_text(body)
    rc = hil_main(["simulate", "S2-T4", "--controller", "pid", "--profile", str(lab), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: ")
    assert __import__("re").search(expected, err[0]), err[0]
    assert not (tmp_path / "r").exists()


def _steps(n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 0.01
    pos = np.tile([0.0, 0.0, 1.0], (n, 1))
    pos[t >= 0.5, 0] = 0.2
    pos[t >= 1.5, 2] = 1.3
    return t, pos


@pytest.mark.parametrize("controller", ["pid", "lee"])
def test_link_latency_delays_the_response_by_exactly_that_time(controller):
    t, pos = _steps()
    # Row 0 repeats the settle setpoint, so a 50 ms late link is a settle 50 ms longer, then the same flight:
    # position k (sampled when row k is sent) is the punctual run's k - 5 (100 Hz rows), to the last bit.
    # The fixed settle only (settle_tol_m=None): the settle-until-within-tolerance phase would end the two
    # runs at different ticks, and this pins the latency alone.
    base = simulate_track(None, controller, t, pos, settle_s=0.55, settle_tol_m=None).pos
    late = simulate_track(None, controller, t, pos, settle_s=0.5, estimate=EstimateModel(link_latency_s=0.05),
                          settle_tol_m=None).pos
    np.testing.assert_array_equal(late[5:], base[:-5])
    assert np.abs(late[60:100, 0] - base[60:100, 0]).max() > 0.01  # and it matters


def test_link_latency_is_the_same_when_stepping_the_simulator_as_the_mavlink_vehicle_does():
    t, pos = _steps(200)
    model = EstimateModel(link_latency_s=0.033)
    batch = simulate_track(None, "mellinger", t, pos, settle_s=0.5, estimate=model, settle_tol_m=None).pos
    sim = Simulator(controller="mellinger", estimate=model)
    sim.reset(pos=tuple(pos[0]), flying=True)
    for _ in range(500):  # the settle phase, setpoint re-sent every tick
        sim.set_setpoint(tuple(pos[0]))
        sim.step(1)
    # the batch's settle setpoints are applied at once; here the last 33 are still in flight, all equal
    seen = []
    for k in range(t.size):
        seen.append(sim.state().pos)
        sim.set_setpoint(tuple(pos[k]))
        sim.step(10)
    np.testing.assert_allclose(np.array(seen), batch, atol=1e-12)


def test_dropout_holds_the_estimate_and_the_vehicle_still_flies():
    sim = Simulator(controller="pid", estimate=EstimateModel(rate_hz=100.0, dropout=0.5), seed=3)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    seen = set()
    for _ in range(1000):
        sim.set_setpoint((0.1, 0.0, 1.0))
        sim.step(1)
        seen.add(sim.estimate().pos)
    assert 30 <= len(seen) <= 70  # about half of the 100 samples of that second arrived
    assert abs(sim.state().pos[0] - 0.1) < 0.03


def test_level_out_keeps_the_last_velocity_and_acceleration_feedforward():
    sp, spe, k = np.zeros(SP_SIZE), np.zeros(SP_SIZE), np.zeros(K_SIZE)
    k[K_ARMED] = k[K_HAVE_SP] = 1.0
    sp[SP_VX:SP_VX + 3] = (0.1, 0.2, 0.3)
    sp[SP_AX:SP_AX + 3] = (1.0, 2.0, 3.0)
    sp[SP_STAMP] = 0.0
    effective_setpoint(0.6, sp, k, spe)  # 600 ms old: supervisorOverrideSetpoint's level-out
    assert spe[SP_MODE] == MODE_LEVEL
    assert list(spe[SP_VX:SP_VX + 3]) == [0.1, 0.2, 0.3] and list(spe[SP_AX:SP_AX + 3]) == [1.0, 2.0, 3.0]


def test_a_motor_exceeds_thrust_max_when_the_battery_allows_and_not_at_3_volts():
    def peak(params) -> float:
        sim = Simulator(params, "mellinger")
        sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
        top = 0.0
        for _ in range(150):
            sim.set_setpoint((0.0, 0.0, 2.0))  # the 1 m step saturates the motors
            sim.step(2)
            top = max(top, max(sim.state().motor_thrust))
        return top

    full = peak(crazyflie2())
    assert 0.15 < full <= crazyflie2().max_thrust_per_motor + 1e-9  # above THRUST_MAX 0.12 N: capped after compensation
    low = crazyflie2().with_overrides({"battery_voltage": 3.0})
    assert peak(low) <= low.max_thrust_per_motor + 1e-9 < 0.115  # the 3.0 V ceiling
