"""MSE and lag on signals whose answer is known; a Flight scores as the paper's two axes."""

import numpy as np
import pytest

from hil.scoring import dtw
from hil.scoring.metrics import Flight, lag, mse, score

pytestmark = pytest.mark.unit

FPS = 29.97


def test_mse_of_a_constant_offset_is_its_square():
    ref = np.linspace(0, 1, 100)
    assert mse(ref, ref + 0.01) == pytest.approx(1e-4)
    assert mse(ref, ref) == 0.0


def test_mse_refuses_series_of_different_length():
    with pytest.raises(ValueError):
        mse(np.zeros(3), np.zeros(4))


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.1234, 0.3])
def test_lag_of_a_delayed_sine_is_the_delay(delay):
    t = np.arange(0, 10, 1 / FPS)
    ref = 0.05 * np.sin(2 * np.pi * 0.8 * t)
    meas = 0.05 * np.sin(2 * np.pi * 0.8 * (t - delay))
    assert lag(t, ref, meas) == pytest.approx(delay, abs=0.004)


def test_lag_is_negative_when_the_response_leads():
    t = np.arange(0, 10, 1 / FPS)
    ref = np.sin(2 * np.pi * 0.5 * t)
    meas = np.sin(2 * np.pi * 0.5 * (t + 0.2))
    assert lag(t, ref, meas) == pytest.approx(-0.2, abs=0.004)


def test_lag_of_a_constant_series_is_zero():
    t = np.arange(0, 2, 1 / FPS)
    assert lag(t, np.ones_like(t), np.sin(t)) == 0.0


def test_score_gives_mse_dtw_and_lag_per_axis():
    t = np.arange(0, 8, 1 / FPS)
    ref = np.column_stack([0.03 * np.sin(3 * t), np.zeros_like(t), 1.0 + 0.02 * np.cos(2 * t)])
    meas = np.column_stack([0.03 * np.sin(3 * (t - 0.1)), np.zeros_like(t), 1.0 + 0.02 * np.cos(2 * t) + 0.005])
    s = score(Flight(t=t, ref=ref, meas=meas))
    assert s.samples == t.size and s.duration_s == pytest.approx(t[-1])
    assert s.z.mse == pytest.approx(0.005**2)
    assert s.x.mse == pytest.approx(mse(ref[:, 0], meas[:, 0]))
    assert s.x.dtw == pytest.approx(dtw.dtw_distance(ref[:, 0], meas[:, 0]))
    assert s.x.lag_s == pytest.approx(0.1, abs=0.005)
    assert s.z.lag_s == pytest.approx(0.0, abs=0.005)
