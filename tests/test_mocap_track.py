"""The per-body Kalman track: accuracy on a noisy path, outlier gating, coasting, loss, re-acquisition."""

import math
import random

import numpy as np
import pytest

from firmware_model.wire.pose import PoseSample
from mocap_bridge.track import FilterConfig, Track, TrackStatus
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

Q1 = (1.0, 0.0, 0.0, 0.0)


def kick_path(t):
    """A smooth 3-D path: 0.2 m sway at 0.5 Hz (peak accel 2 m/s^2) with a vertical 1 Hz bob."""
    w = 2 * math.pi * 0.5
    pos = (0.2 * math.sin(w * t), 0.1 * math.cos(w * t), 1.0 + 0.06 * math.sin(2 * w * t))
    vel = (0.2 * w * math.cos(w * t), -0.1 * w * math.sin(w * t), 0.12 * w * math.cos(2 * w * t))
    return pos, vel


def run_noisy(noise_m, rate=120.0, seconds=10.0, seed=3):
    rng = random.Random(seed)
    track = Track(FilterConfig(noise_m=noise_m))
    err_p, err_v, err_raw, err_diff = [], [], [], []
    prev = None
    for k in range(int(seconds * rate)):
        t = k / rate + rng.uniform(-0.0005, 0.0005)  # timestamp jitter: dt is taken from the samples
        p, v = kick_path(t)
        m = tuple(pi + rng.gauss(0.0, noise_m) for pi in p)
        est = track.update(PoseSample(t, m, Q1))
        assert est.accepted, f"false rejection at t={t:.3f}"
        if k > rate:  # after one second of convergence
            err_p.append(np.subtract(est.pos, p))
            err_v.append(np.subtract(est.vel, v))
            err_raw.append(np.subtract(m, p))
            err_diff.append(np.subtract(np.subtract(m, prev[1]) / (t - prev[0]), v))
        prev = (t, m)
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.square(e), axis=1))))  # noqa: E731
    return rms(err_p), rms(err_v), rms(err_raw), rms(err_diff)


# measured (seed 3): 0.5 mm noise -> pos 0.81 mm (raw 0.86), vel 0.128 m/s (differencing 0.145);
#                    2 mm noise   -> pos 2.78 mm (raw 3.44), vel 0.212 m/s (differencing 0.580)
@pytest.mark.parametrize("noise_m, pos_bound_m, vel_ratio", [(0.0005, 0.00085, 0.95), (0.002, 0.0030, 0.40)])
def test_filter_beats_raw_samples_on_a_known_noisy_path(noise_m, pos_bound_m, vel_ratio):
    pos_rms, vel_rms, raw_rms, diff_rms = run_noisy(noise_m)
    # 3-D RMS errors: position below the raw mocap samples', velocity below finite differencing's
    assert pos_rms < 0.97 * raw_rms
    assert pos_rms < pos_bound_m
    assert vel_rms < vel_ratio * diff_rms


def test_filter_follows_a_hard_kick_without_false_rejections():
    track = Track()
    rng = random.Random(1)
    w = 2 * math.pi * 2.0  # 0.2 m at 2 Hz: 31.6 m/s^2 peak, four times the profile's max_accel
    worst = 0.0
    for k in range(600):
        t = k / 120.0
        p = (0.2 * math.sin(w * t), 0.0, 1.0)
        est = track.update(PoseSample(t, tuple(x + rng.gauss(0, 0.0005) for x in p), Q1))
        assert est.accepted
        if k > 60:
            worst = max(worst, abs(est.pos[0] - p[0]))
    assert worst < 0.003


def converged_track(n=240, pos=(0.5, -0.2, 1.0)):
    track = Track()
    rng = random.Random(0)
    for k in range(n):
        est = track.update(PoseSample(k / 120.0, tuple(x + rng.gauss(0, 0.0005) for x in pos), Q1))
    assert est.status is TrackStatus.TRACKING
    return track, n / 120.0


def test_a_30cm_jump_for_one_sample_is_rejected_and_the_track_continues():
    track, t = converged_track()
    jumped = track.update(PoseSample(t, (0.8, -0.2, 1.0), Q1))  # a marker swap: +0.3 m in x
    assert not jumped.accepted
    assert jumped.status is TrackStatus.COASTING
    assert abs(jumped.pos[0] - 0.5) < 0.002  # the estimate did not follow the jump
    back = track.update(PoseSample(t + 1 / 120.0, (0.5, -0.2, 1.0), Q1))
    assert back.accepted and back.status is TrackStatus.TRACKING
    assert track.counts["rejected"] == 1 and back.reset_counter == 0


def test_dropout_coasts_then_is_lost_then_reacquires_with_a_new_reset_counter():
    track, t = converged_track()
    coast = track.predict(t + 0.05)
    assert coast.status is TrackStatus.COASTING and not coast.accepted
    assert abs(coast.pos[0] - 0.5) < 0.012  # 50 ms on a ~0.1 m/s velocity estimate noise
    assert coast.pos_cov[0][0] > track.predict(t).pos_cov[0][0]  # uncertainty grows while coasting
    assert 0 < coast.quality < 100
    lost = track.predict(t + 0.25)  # past lost_after_s = 0.2
    assert lost.status is TrackStatus.LOST and lost.quality == 0
    # re-acquisition somewhere else: a new track, confirmed after confirm_n samples
    first = track.update(PoseSample(t + 0.3, (0.0, 0.0, 1.5), Q1))
    assert first.status is TrackStatus.ACQUIRING and first.reset_counter == 1
    track.update(PoseSample(t + 0.3 + 1 / 120, (0.0, 0.0, 1.5), Q1))
    third = track.update(PoseSample(t + 0.3 + 2 / 120, (0.0, 0.0, 1.5), Q1))
    assert third.status is TrackStatus.TRACKING and abs(third.pos[2] - 1.5) < 1e-3


def test_a_persistent_jump_is_taken_up_before_the_loss_timeout():
    # the body really moved (carried by hand, or a lasting marker swap): every sample is 0.3 m off.
    # The gate widens as the prediction ages; within lost_after_s the track follows the new position
    # (as motion, or as a new track), and it never stays stuck on the old one.
    track, t = converged_track()
    for k in range(1, 61):
        est = track.update(PoseSample(t + k / 120.0, (0.8, -0.2, 1.0), Q1))
        if est.accepted:
            break
    assert k / 120.0 <= 0.2
    for k2 in range(k + 1, k + 60):
        est = track.update(PoseSample(t + k2 / 120.0, (0.8, -0.2, 1.0), Q1))
    assert est.status is TrackStatus.TRACKING and abs(est.pos[0] - 0.8) < 0.002


def test_publisher_restart_with_a_clock_reset_starts_a_new_track():
    track, t = converged_track(n=360)
    est = track.update(PoseSample(0.0, (0.5, -0.2, 1.0), Q1))  # the emulator restarted: sim time from 0
    assert est is not None and est.accepted and est.reset_counter == 1


def test_reordered_and_duplicated_samples_are_ignored():
    track, t = converged_track()
    last = t - 1 / 120.0
    assert track.update(PoseSample(last, (0.5, -0.2, 1.0), Q1)) is None
    assert track.update(PoseSample(last - 0.01, (0.5, -0.2, 1.0), Q1)) is None
    assert track.counts["stale"] == 2


def test_an_unconfirmed_track_contradicted_by_the_next_sample_restarts_there():
    track = Track()
    track.update(PoseSample(0.0, (3.0, 3.0, 3.0), Q1))  # a stray first sample
    est = track.update(PoseSample(1 / 120, (0.0, 0.0, 1.0), Q1))
    assert est.status is TrackStatus.ACQUIRING and est.pos == pytest.approx((0.0, 0.0, 1.0))


@pytest.mark.parametrize("field, value", [("noise_m", 0.0), ("accel_psd", -1.0), ("lost_after_s", math.nan), ("confirm_n", 0)])
def test_bad_filter_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(InputError, match=field):
        FilterConfig(**{field: value})


def test_per_axis_filter_matches_the_full_six_state_kalman_filter():
    # the track runs the three axes as columns of one 2-state filterpy filter; a plain 6-state filterpy
    # KalmanFilter (block F, Q, isotropic R) on the same accepted samples must give the same estimates
    import numpy as np
    from filterpy.kalman import KalmanFilter

    from firmware_model.wire.pose import PoseSample
    from mocap_bridge.track import FilterConfig, Track

    cfg = FilterConfig()
    rng = random.Random(11)
    track = Track(cfg)
    ref = KalmanFilter(dim_x=6, dim_z=3)
    ref.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    ref.R = np.eye(3) * cfg.noise_m**2
    t_prev = None
    for k in range(400):
        t = k / 360.0 + rng.uniform(-2e-4, 2e-4)
        pos = (0.3 * math.sin(3 * t) + rng.gauss(0, 5e-4), 0.2 * math.cos(2 * t), 1.0 + rng.gauss(0, 5e-4))
        est = track.update(PoseSample(t, pos, (1.0, 0.0, 0.0, 0.0)))
        if t_prev is None:
            ref.x = np.array([[pos[0]], [pos[1]], [pos[2]], [0.0], [0.0], [0.0]])
            ref.P = np.diag([cfg.noise_m**2] * 3 + [cfg.init_vel_std**2] * 3)
        else:
            dt, q = t - t_prev, cfg.accel_psd
            i3 = np.eye(3)
            ref.F = np.block([[i3, dt * i3], [0 * i3, i3]])
            ref.Q = np.block([[q * dt**3 / 3 * i3, q * dt**2 / 2 * i3], [q * dt**2 / 2 * i3, q * dt * i3]])
            ref.predict()
            ref.update(np.array([[pos[0]], [pos[1]], [pos[2]]]))
        t_prev = t
        assert est.accepted
        assert np.allclose(est.pos, ref.x[:3, 0], rtol=0, atol=1e-12)
        assert np.allclose(est.vel, ref.x[3:, 0], rtol=0, atol=1e-9)
        assert np.allclose(est.pos_cov, ref.P[:3, :3], rtol=1e-9, atol=1e-18)
        assert np.allclose(est.vel_cov, ref.P[3:, 3:], rtol=1e-9, atol=1e-15)


def test_closed_form_update_equals_filterpys_step_on_random_priors():
    from filterpy.kalman import KalmanFilter

    from mocap_bridge.track import _closed_form_update

    rng = random.Random(5)
    for _ in range(500):
        r = rng.uniform(1e-8, 1e-4)
        a, d = rng.uniform(1e-8, 1e-2), rng.uniform(1e-6, 10.0)
        b = rng.uniform(-0.9, 0.9) * math.sqrt(a * d)  # a valid covariance
        x = [[rng.gauss(0, 1) for _ in range(3)], [rng.gauss(0, 2) for _ in range(3)]]
        z = [x[0][i] + rng.gauss(0, 0.01) for i in range(3)]
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x, kf.P, kf.R, kf.H = np.array(x), np.array([[a, b], [b, d]]), np.array([[r]]), np.array([[1.0, 0.0]])
        kf.update(np.array([z]), H=kf.H)
        got_x, got_p = _closed_form_update(x, [[a, b], [b, d]], tuple(z[i] - x[0][i] for i in range(3)), r)
        np.testing.assert_allclose(got_x, kf.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got_p, kf.P, rtol=1e-9, atol=1e-18)


def test_closed_form_track_gives_the_filterpy_tracks_estimates_through_jumps_and_dropouts():
    from mocap_bridge.track import KalmanStep

    fast, ref = Track(FilterConfig()), Track(FilterConfig(step=KalmanStep.FILTERPY))
    rng = random.Random(8)
    statuses = set()
    for k in range(1500):
        t = k / 360.0
        if 400 <= k < 520:  # a dropout longer than lost_after_s: lost, then a new track
            continue
        p, _ = kick_path(t)
        m = tuple(pi + rng.gauss(0.0, 5e-4) + (0.3 if k % 97 == 50 else 0.0) for pi in p)  # with jumps
        a, b = fast.update(PoseSample(t, m, Q1)), ref.update(PoseSample(t, m, Q1))
        assert (a.status, a.accepted, a.reset_counter, a.quality) == (b.status, b.accepted, b.reset_counter, b.quality)
        np.testing.assert_allclose(a.pos + a.vel, b.pos + b.vel, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(a.pos_cov + a.vel_cov, b.pos_cov + b.vel_cov, rtol=1e-7, atol=1e-18)
        statuses.add(a.status)
    assert statuses >= {TrackStatus.ACQUIRING, TrackStatus.TRACKING, TrackStatus.COASTING}
    assert fast.reset_counter == ref.reset_counter == 1


def test_an_unknown_kalman_step_is_refused_naming_the_field():
    with pytest.raises(InputError, match="step"):
        FilterConfig(step="numba")


def test_vectorised_update_over_bodies_equals_filterpys_step_for_each_body():
    from filterpy.kalman import KalmanFilter

    from bench.bridge_inprocess import closed_form_update_many

    rng = np.random.default_rng(6)
    n, r = 12, 2.5e-7
    a, d = rng.uniform(1e-8, 1e-2, n), rng.uniform(1e-6, 10.0, n)
    b = rng.uniform(-0.9, 0.9, n) * np.sqrt(a * d)
    P = np.stack([np.stack([a, b], 1), np.stack([b, d], 1)], 1)
    x, z = rng.normal(0, 1, (n, 2, 3)), rng.normal(0, 1e-2, (n, 3))
    got_x, got_p = closed_form_update_many(x, P, z - x[:, 0, :], r)
    for i in range(n):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.x, kf.P, kf.R, kf.H = x[i].copy(), P[i].copy(), np.array([[r]]), np.array([[1.0, 0.0]])
        kf.update(z[i][None, :], H=kf.H)
        np.testing.assert_allclose(got_x[i], kf.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got_p[i], kf.P, rtol=1e-9, atol=1e-18)
