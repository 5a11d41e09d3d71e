"""Kalman + RTS smoothing: quantized, noisy digitized kicks must not turn into speed spikes."""

from __future__ import annotations

import numpy as np
import pytest

from trajectories import Trajectory
from trajectories.smoothing import smooth

pytestmark = pytest.mark.unit

FPS = 30.0
PX = 0.0012  # m per pixel, a 480p infant video
EDGE = 15  # samples ignored at each end (a smoother has no future at the end)


def _digitize(x, z, seed):
    """Return a Trajectory of the true path rounded to pixels after a 0.4 px clicking error."""
    rng = np.random.default_rng(seed)
    t = np.arange(x.size) / FPS
    qx = np.rint(x / PX + 0.4 * rng.standard_normal(x.size)) * PX
    qz = np.rint(z / PX + 0.4 * rng.standard_normal(z.size)) * PX
    return Trajectory(t=t, x=qx, z=qz, fps=FPS, id="test", source="test", metadata={"m_per_px": str(PX)})


def _min_jerk_kicks(t, amp=0.10, stroke=0.25, period=1.0):
    """Return position and speed of flexion/extension minimum-jerk kicks (peak speed 1.875 amp/stroke)."""
    p, v = np.zeros_like(t), np.zeros_like(t)
    for start in np.arange(0.5, t[-1] - 1.0, period):
        for a, p0, p1 in ((start, 0.0, amp), (start + stroke, amp, 0.0)):
            m = (t >= a) & (t < a + stroke)
            s = (t[m] - a) / stroke
            p[m] = p0 + (p1 - p0) * (10 * s**3 - 15 * s**4 + 6 * s**5)
            v[m] = (p1 - p0) * (30 * s**2 - 60 * s**3 + 30 * s**4) / stroke
    return p, v


def test_sine_kicks_speed_error_below_0p04_mps_with_pixel_quantization():
    t = np.arange(0, 10, 1 / FPS)
    w = 2 * np.pi * 1.5  # 1.5 Hz kicking, 6 cm: peak speed 0.57 m/s
    traj = _digitize(0.06 * np.sin(w * t), 0.03 * np.sin(w * t + 0.7), seed=1)
    sm = smooth(traj)
    err = np.hypot(sm.vx - 0.06 * w * np.cos(w * t), sm.vz - 0.03 * w * np.cos(w * t + 0.7))[EDGE:-EDGE]
    assert err.max() < 0.04
    assert np.sqrt(np.mean(err**2)) < 0.02


def test_min_jerk_kicks_speed_error_below_0p12_mps_and_peak_within_10_percent():
    t = np.arange(0, 10, 1 / FPS)
    p, v = _min_jerk_kicks(t)  # 10 cm in 0.25 s: 0.75 m/s, 9.2 m/s^2 peaks
    sm = smooth(_digitize(p, 0.5 * p, seed=2))
    err = np.hypot(sm.vx - v, sm.vz - 0.5 * v)[EDGE:-EDGE]
    assert err.max() < 0.12
    true_peak = np.hypot(v, 0.5 * v).max()
    assert abs(sm.speed.max() - true_peak) < 0.1 * true_peak


def test_held_posture_reads_below_0p03_mps_despite_pixel_steps():
    n = 600
    traj = _digitize(np.full(n, 0.0301), np.full(n, -0.0204), seed=3)
    raw_speed = np.hypot(np.diff(traj.x), np.diff(traj.z)) * FPS
    assert raw_speed.max() > 0.05  # frame differencing: 1-2 px steps read as 4-8 cm/s motion
    sm = smooth(traj)
    assert sm.speed[EDGE:-EDGE].max() < 0.03
    assert sm.accel[EDGE:-EDGE].max() < 1.0


def test_acceleration_error_below_2_mps2_half_of_frame_second_differences():
    t = np.arange(0, 10, 1 / FPS)
    w = 2 * np.pi * 1.5  # 5.3 m/s^2 peaks
    traj = _digitize(0.06 * np.sin(w * t), np.zeros_like(t), seed=4)
    true_a = -0.06 * w * w * np.sin(w * t)
    sm = smooth(traj)
    fd_a = np.diff(traj.x, 2) * FPS * FPS  # frame-by-frame second difference
    sm_err = np.abs(sm.ax - true_a)[EDGE:-EDGE].max()
    fd_err = np.abs(fd_a - true_a[1:-1])[EDGE:-EDGE].max()
    assert sm_err < 2.0 and sm_err < 0.5 * fd_err


def test_smoothed_arrays_align_with_the_source_samples():
    traj = _digitize(np.linspace(0, 0.1, 90), np.zeros(90), seed=5)
    sm = smooth(traj)
    for arr in (sm.x, sm.z, sm.vx, sm.vz, sm.ax, sm.az):
        assert arr.shape == traj.t.shape and np.all(np.isfinite(arr))
    np.testing.assert_array_equal(sm.t, traj.t)
    assert abs(np.median(sm.vx[EDGE:-EDGE]) - 0.1 / (89 / FPS)) < 0.01  # a 3.4 cm/s ramp


def test_uneven_sampling_uses_each_interval():
    rng = np.random.default_rng(6)
    t = np.cumsum(rng.uniform(0.02, 0.05, 200))  # a hand-made file with jittery frame times
    t -= t[0]
    traj = Trajectory(t=t, x=0.2 * t, z=-0.1 * t, fps=30.0, id="uneven", source="test", metadata={"m_per_px": "0.0005"})
    sm = smooth(traj)
    np.testing.assert_allclose(sm.vx[EDGE:-EDGE], 0.2, atol=0.01)
    np.testing.assert_allclose(sm.vz[EDGE:-EDGE], -0.1, atol=0.01)
