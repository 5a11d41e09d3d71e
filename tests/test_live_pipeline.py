"""The live pipeline without a vehicle: the pose stream contract, the replayed camera, the gates, the prediction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.live.pipeline import AnkleFilter, FilterParams, Placement
from hil.live.replay_source import FrameKind, ReplayOptions, plan_frames
from hil.live.stream import PoseInfo, PoseSample, decode_info, decode_sample, parse_key
from trajectories import load_trajectory
from trajectories.dataset import bundled_ids
from trajectories.errors import InputError

pytestmark = [pytest.mark.unit]


def test_sample_round_trips_and_pixels_convert_with_the_calibration():
    s = PoseSample(t=1.5, frame=45, x=320.0, y=100.0, confidence=0.9)
    assert decode_sample(s.encode(), "pose/a/b") == s
    info = decode_info(PoseInfo(fps=30.0, source="dlc", units="px", m_per_px=0.002).encode(), "pose/a/info")
    assert info.metres(s) == pytest.approx((0.64, -0.2))  # image y points down, the camera plane's up


@pytest.mark.parametrize("payload, field", [(b'{"t":1,"frame":0,"x":0,"y":0}', "confidence"),
                                            (b'{"t":1,"frame":-1,"x":0,"y":0,"confidence":1}', "frame"),
                                            (b'{"t":1,"frame":0,"x":0,"y":0,"confidence":2}', "confidence"),
                                            (b'{"t":1,"frame":0,"x":0,"y":0,"confidence":1,"z":0}', "'z'"),
                                            (b"not json", "not JSON")])
def test_malformed_samples_are_refused_naming_the_field(payload, field):
    with pytest.raises(InputError, match=field):
        decode_sample(payload, "pose/a/b")


def test_pose_key_must_be_pose_subject_keypoint():
    assert parse_key("pose/infant1/ankle_left") == ("infant1", "ankle_left")
    for bad in ("mocap/infant1/ankle", "pose/infant1", "pose/in*/ankle", "pose/infant1/info"):
        with pytest.raises(InputError):
            parse_key(bad)


def test_replay_plan_is_seeded_and_injects_each_fault():
    traj = load_trajectory("S3-T3")
    opts = ReplayOptions(drop=0.1, low_confidence=0.1, outliers=0.1, seed=4, dropout=(2.0, 1.0))
    a, b = plan_frames(traj, opts), plan_frames(traj, opts)
    assert a.kind == b.kind and np.array_equal(a.x, b.x)
    kinds = {k: a.kind.count(k) for k in FrameKind}
    assert all(kinds[k] > 5 for k in FrameKind)
    in_dropout = (a.t >= 2.0) & (a.t < 3.0)
    assert all(a.kind[i] is FrameKind.DROPPED for i in np.flatnonzero(in_dropout))
    assert np.all(np.diff(a.publish) >= 0.0) and np.all(a.publish >= a.t)  # never early, never reordered
    out = [i for i, k in enumerate(a.kind) if k is FrameKind.OUTLIER]
    assert np.allclose(np.hypot(a.x[out] - a.true_x[out], a.z[out] - a.true_z[out]), opts.outlier_m)


def test_gates_reject_low_confidence_and_outliers_and_reacquire_a_real_move():
    f = AnkleFilter(FilterParams(min_confidence=0.5, jump_m=0.05, reacquire_after=3))
    for k in range(10):
        assert f.step(k / 30, (0.0, 0.0), 0.9, (0.0, 0.0)).accepted
    assert f.step(10 / 30, (0.0, 0.0), 0.2, (0.0, 0.0)).reason == "confidence"
    assert f.step(11 / 30, (0.3, 0.0), 0.9, (0.0, 0.0)).reason == "jump"
    assert f.step(12 / 30, (0.0, 0.001), 0.9, (0.0, 0.0)).accepted  # the outlier did not move the track
    assert f.step(13 / 30, (0.3, 0.0), 0.9, (0.0, 0.0)).reason == "jump"
    assert f.step(14 / 30, (0.3, 0.0), 0.9, (0.0, 0.0)).reason == "jump"
    e = f.step(15 / 30, (0.3, 0.0), 0.9, (0.0, 0.0))
    assert e.accepted and e.reacquired and e.filtered == pytest.approx((0.3, 0.0))


def _prediction_error(tid: str, horizon: float, predict: bool) -> float:
    tr = load_trajectory(tid)
    f = AnkleFilter()
    err = []
    for k in range(tr.n):
        e = f.step(float(tr.t[k]), (float(tr.x[k]), float(tr.z[k])), 1.0, (horizon, horizon))
        t_ahead = float(tr.t[k]) + horizon
        if t_ahead > tr.t[-1]:
            break
        p = e.predicted if predict else e.measured
        err.append((p[0] - np.interp(t_ahead, tr.t, tr.x)) ** 2 + (p[1] - np.interp(t_ahead, tr.t, tr.z)) ** 2)
    return float(np.mean(err))


def test_prediction_lowers_the_error_of_following_the_ankle_late():
    # what a vehicle 0.13 s late behind a 0.03 s camera makes of the ankle, with and without prediction
    ratios = [_prediction_error(t, 0.16, False) / _prediction_error(t, 0.16, True) for t in bundled_ids()]
    assert math.exp(np.mean(np.log(ratios))) > 1.25


def test_predictor_beats_the_damped_velocity_a_position_only_vehicle_delay_ahead():
    # 0.46 s: mellinger's lag behind positions alone; extrapolating the velocity that far overshoots each reversal
    h = 0.46
    hold = vel = pred = 0.0
    for tid in ("S2-T4", "S6-T1", "S7-T2"):
        tr = load_trajectory(tid)
        f = AnkleFilter()
        for k in range(tr.n):
            t = float(tr.t[k])
            e = f.step(t, (float(tr.x[k]), float(tr.z[k])), 1.0, (h, h))
            if t + h > tr.t[-1]:
                break
            truth = (np.interp(t + h, tr.t, tr.x), np.interp(t + h, tr.t, tr.z))
            g = f.gain(h)
            hold += sum((e.filtered[i] - truth[i]) ** 2 for i in (0, 1))
            vel += sum((e.filtered[i] + g * e.velocity[i] - truth[i]) ** 2 for i in (0, 1))
            pred += sum((e.predicted[i] - truth[i]) ** 2 for i in (0, 1))
    assert vel > hold > 1.3 * pred


def test_predictor_stays_put_on_a_still_ankle_and_off_without_a_horizon():
    f = AnkleFilter()
    rng = np.random.default_rng(0)
    for k in range(30 * 180):  # 3 min still, one pixel of noise: forgetting must not blow the predictor up
        e = f.step(k / 30, tuple(0.1 + rng.normal(0.0, 0.0015, 2)), 1.0, (0.5, 0.5))
    assert all(math.isfinite(w) for pr in f.predictors for w in pr.w)
    assert abs(e.predicted[0] - e.filtered[0]) < 0.003 and abs(e.predicted[1] - e.filtered[1]) < 0.003
    e = f.step(180.1, (0.1, 0.1), 1.0, (0.0, 0.0))
    assert e.predicted == e.filtered


def test_placement_lands_the_first_sample_on_the_origin():
    p = Placement(origin=(0.0, 0.5, 1.0), scale=2.0, first=(0.1, 0.2))
    assert p.lab((0.1, 0.2)) == (0.0, 0.5, 1.0)
    assert p.lab((0.15, 0.1)) == pytest.approx((0.1, 0.5, 0.8))


def test_the_written_out_filter_is_filterpys_own_on_a_faulty_camera():
    # filterpy's 4-state filter as the pipeline first built it: the reference the closed form must equal
    from filterpy.kalman import KalmanFilter

    p = FilterParams()
    plan = plan_frames(load_trajectory("S5-T2"), ReplayOptions(drop=0.1, jitter_s=0.004, seed=3))
    f, kf, t_last = AnkleFilter(p), None, 0.0
    for k in range(plan.n):
        if plan.kind[k] is FrameKind.DROPPED:
            continue
        t, m = float(plan.t[k]), (float(plan.x[k]), float(plan.z[k]))
        e = f.step(t, m, 1.0, (0.0, 0.0))
        if kf is None:
            kf = KalmanFilter(dim_x=4, dim_z=2)
            kf.x = np.array([m[0], 0.0, m[1], 0.0])
            kf.H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
            kf.R = np.eye(2) * p.meas_sd_m ** 2
            kf.P = np.diag([p.meas_sd_m ** 2, p.max_speed ** 2] * 2)
        else:
            dt, q = t - t_last, p.accel_psd
            a, b, c = 0.25 * dt ** 4 * q, 0.5 * dt ** 3 * q, dt * dt * q
            kf.predict(F=np.array([[1, dt, 0, 0], [0, 1, 0, 0], [0, 0, 1, dt], [0, 0, 0, 1.0]]),
                       Q=np.array([[a, b, 0, 0], [b, c, 0, 0], [0, 0, a, b], [0, 0, b, c]]))
            kf.update(np.array(m))
        t_last = t
        assert e.accepted
        assert e.filtered == pytest.approx((kf.x[0], kf.x[2]), abs=1e-12)
        assert e.velocity == pytest.approx((kf.x[1], kf.x[3]), abs=1e-9)
        assert f.P == pytest.approx((kf.P[0, 0], kf.P[0, 1], kf.P[1, 1]), rel=1e-9, abs=1e-18)
        assert kf.P[2, 2] == pytest.approx(kf.P[0, 0], rel=1e-12) and kf.P[0, 2] == 0.0


def test_predicted_velocity_beats_the_filtered_one_at_the_feedforward_horizon():
    # 0.05 s: the camera's 30 ms and mellinger's z lag with feedforward, what the mirror's z velocity covers
    h, d = 0.05, 1.0 / 30.0
    kf = pred = 0.0
    for tid in ("S2-T4", "S4-T1", "S7-T2"):
        tr = load_trajectory(tid)
        f = AnkleFilter()
        for k in range(tr.n):
            t = float(tr.t[k])
            e = f.step(t, (float(tr.x[k]), float(tr.z[k])), 1.0, (h, h))
            if t + h + d > tr.t[-1]:
                break
            for i, y in ((0, tr.x), (1, tr.z)):
                truth = (np.interp(t + h + d, tr.t, y) - np.interp(t + h - d, tr.t, y)) / (2 * d)
                kf += (e.velocity[i] - truth) ** 2
                pred += (e.predicted_velocity[i] - truth) ** 2
    assert kf > 1.6 * pred, (kf, pred)  # 2.0x measured: the filter's velocity lags a stroke's turn
