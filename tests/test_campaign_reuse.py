"""What a campaign or tuning worker reuses between runs (settled hover) gives the numbers a fresh run gives, bit for bit."""

import numpy as np
import pytest

from firmware_model.crazyflie import simulator
from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import crazyflie2

T = np.arange(0.0, 1.5, 1 / 30)
POS = np.column_stack([0.05 * np.sin(T), np.zeros_like(T), 1.0 + 0.03 * np.sin(2 * T)])


def _fly(controller, gains=None, estimate=None):
    track = simulator.simulate_track(crazyflie2(), controller, T, POS, estimate=estimate, settle_s=0.5, gains=gains)
    return track.pos.tobytes(), track.steps, track.saturated_ticks, track.pos_min, track.pos_max, track.max_tilt_deg


@pytest.fixture
def settles(monkeypatch):
    """Count the settles actually flown (not taken from the remembered ones)."""
    flown = []
    real = simulator._fly

    def counting(*args):
        flown.append(args[0].controller)
        return real(*args)

    monkeypatch.setattr(simulator, "_fly", counting)
    monkeypatch.setattr(simulator, "_SETTLED", type(simulator._SETTLED)())
    return flown


@pytest.mark.sim
@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_a_remembered_settle_flies_the_same_track_as_a_fresh_one(settles, controller):
    fresh = _fly(controller)
    again = _fly(controller)
    assert settles == [controller]  # the second track started from the remembered settle
    assert again == fresh


@pytest.mark.unit
def test_other_gains_or_controllers_settle_afresh_and_fly_differently(settles):
    base = _fly("pid")
    soft = _fly("pid", gains={"CF_PID_Z_KP": 1.0})
    _fly("mellinger")
    assert settles == ["pid", "pid", "mellinger"]
    assert soft[0] != base[0]
    simulator._SETTLED.clear()
    assert _fly("pid", gains={"CF_PID_Z_KP": 1.0}) == soft  # the fresh settle of those gains: the same track


@pytest.mark.unit
def test_a_noisy_estimate_is_never_settled_from_memory(settles):
    noisy = EstimateModel(rate_hz=100.0, latency_s=0.018, pos_noise_m=0.0005)
    first = _fly("pid", estimate=noisy)
    second = _fly("pid", estimate=noisy)
    assert settles == ["pid", "pid"]  # the noise generator's state is not in the arrays: no reuse
    assert first == second  # each run reseeds the noise: still reproducible
