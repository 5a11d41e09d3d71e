"""`[estimate] model = "kalman"` in the emulated Crazyflie: the firmware's filter between mocap and controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.kalman import KF_RESETS
from firmware_model.crazyflie.simulator import Simulator
from safety.profile import profile_from_mapping
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

MOCAP_18MS = dict(model="kalman", rate_hz=100.0, latency_s=0.018, pos_noise_m=0.0005)


def _hover(em: EstimateModel, seconds: float, drop: tuple[float, float] | None = None) -> tuple[float, float]:
    """Return the largest |estimate - truth| (m) and |truth - setpoint| (m) of a hover at (0, 0, 1)."""
    sim = Simulator(None, "pid", em, seed=3)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    worst_est = worst_pos = 0.0
    for _ in range(int(seconds * 100)):
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(10)
        tru, est = sim.state(), sim.estimate()
        worst_est = max(worst_est, math.dist(tru.pos, est.pos))
        worst_pos = max(worst_pos, math.dist(tru.pos, (0.0, 0.0, 1.0)))
    return worst_est, worst_pos


def test_kalman_hover_flies_as_the_ideal_estimate_does_on_late_noisy_mocap():
    # pid's own settle from a fresh start (about 4 cm) dominates both; the filter adds under 2 mm to it
    est_err, pos_err = _hover(EstimateModel(**MOCAP_18MS), 3.0)
    _, pos_ideal = _hover(EstimateModel(), 3.0)
    assert est_err < 0.003 and abs(pos_err - pos_ideal) < 0.002


def test_kalman_without_mocap_dead_reckons_on_the_imu_and_drifts():
    # no mocap sample ever arrives: the filter predicts on the IMU alone; with the datasheet's noise the
    # estimate drifts off the truth, slowly (no bias), and the supervisor's bounds never reset it
    sim = Simulator(None, "pid", EstimateModel(**{**MOCAP_18MS, "dropout": 0.999}), seed=3)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.set_setpoint((0.0, 0.0, 1.0))
    sim.step(1000)
    drift = math.dist(sim.state().pos, sim.estimate().pos)
    assert 1e-5 < drift < 0.05 and sim._kf[KF_RESETS] == 0.0


def test_kalman_gyro_bias_tilts_the_estimate_not_the_truth_alone():
    # an uncalibrated gyro bias: the attitude estimate is corrected only through position, so the
    # vehicle leans and wanders; the controllers still hold it within a few cm
    em = EstimateModel(**MOCAP_18MS, imu_gyro_bias_radps=(0.02, 0.0, 0.0))
    _, pos_err = _hover(em, 3.0)
    _, pos_ok = _hover(EstimateModel(**MOCAP_18MS), 3.0)
    assert pos_ok < pos_err < 0.05


def test_kalman_takes_external_poses_as_extpos():
    sim = Simulator(None, "mellinger", EstimateModel(model="kalman"), seed=1)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    for i in range(200):  # the mocap says 2 cm further in x than the filter started: the estimate follows
        if i % 10 == 0:
            sim.set_external_estimate((0.02, 0.0, 1.0), (0.0, 0.0, 0.0))
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(1)
    assert sim.estimate().pos[0] > 0.01


def test_kalman_fuses_an_external_pose_attitude_as_mm_pose_does():
    sim = Simulator(None, "mellinger", EstimateModel(model="kalman"), seed=1)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.use_external_estimate(True)
    yaw = 0.1  # rad: the mocap says the vehicle is turned; the filter's attitude follows the extpose
    for i in range(200):
        if i % 10 == 0:
            sim.set_external_estimate((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), quat=(math.cos(yaw / 2), 0.0, 0.0,
                                                                               math.sin(yaw / 2)))
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(1)
    qw, _, _, qz = sim.estimate().quat
    true_qw, _, _, true_qz = sim.state().quat
    assert 2 * math.atan2(qz, qw) - 2 * math.atan2(true_qz, true_qw) > 0.05


def test_default_estimate_is_direct_and_kalman_sees_a_filtered_gyro():
    assert EstimateModel().model == "direct"
    sim = Simulator(None, "pid", EstimateModel(model="kalman", imu_gyro_noise_radps=0.05), seed=2)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    rates = []
    for _ in range(300):
        sim.set_setpoint((0.0, 0.0, 1.0))
        sim.step(1)
        rates.append(sim.estimate().omega[0] - sim.state().omega[0])
    assert 0.0 < np.std(rates) < 0.05 * 0.6  # 80 Hz low-pass of 1 kHz white noise: well under its std


def test_profile_estimate_model_reaches_the_estimate_and_a_bad_one_names_file_and_key():
    p = profile_from_mapping({"estimate": {"model": "kalman", "imu_acc_bias_mps2": [0.1, 0.0, 0.0]}},
                             source="lab.toml")
    em = EstimateModel.from_mapping(p.estimate, where=f"{p.source}: [estimate]")
    assert em.model == "kalman" and em.imu_acc_bias_mps2 == (0.1, 0.0, 0.0)
    with pytest.raises(InputError, match=r"^lab.toml: \[estimate\] model: must be a string"):
        profile_from_mapping({"estimate": {"model": 1}}, source="lab.toml")
    with pytest.raises(InputError, match=r"^lab.toml: \[estimate\] imu_gyro_bias_radps: must be a list of 3"):
        profile_from_mapping({"estimate": {"imu_gyro_bias_radps": 0.1}}, source="lab.toml")
