"""The causal pipeline of `hil live`, one pose sample at a time: gates, Kalman filter, prediction, placement.

    sample -> confidence gate -> jump gate -> Kalman filter (constant velocity, filterpy's, per axis)
           -> prediction ahead by the horizon (source latency + the vehicle's identified delay): an online
              least-squares predictor of the filtered ankle (`AxisPredictor`), per axis
           -> placement into the lab (the paper's mapping: origin + scale * (p - p_first))

Everything before the guard; `hil.live.session` passes the result through
`safety.guard.Guard` (the only road to the vehicle). No future is used: each
output depends on the samples received so far.

The jump gate compares a measurement with the filter's prediction for its
capture time; the allowed distance grows with the time since the last
accepted sample (``jump_m + max_speed * dt``), and after ``reacquire_after``
rejections in a row the track re-starts on the measurement (the ankle really
is there: a gate must not lose the infant for good).

Why a learned predictor and not the Kalman velocity: a kicking ankle
reverses every 0.2-0.6 s, so extrapolating its velocity overshoots at every
reversal. Measured on the 13 trials (`python -m bench live`, the camera's
30 ms included), the error of no prediction over the error of the
prediction is, 0.16 / 0.3 / 0.45 s ahead, 1.29 / 0.85 / 0.69 with the damped
velocity (worse than none beyond 0.16 s) and 1.91 / 1.78 / 1.65 with this
predictor. The horizon depends on what the setpoints carry: mellinger follows
positions alone 0.46 s late in x, 0.26 s in z (`position_only_delay`), and z
with its velocity and acceleration 0.02 s late; so the mirror sends x as a
position, predicted 0.46 s ahead, and z with its predicted velocity and
acceleration, predicted 0.02 s ahead
(`mirror_delay`). It regresses the ankle's displacement one horizon later,
and its velocity and acceleration then (central differences of the filtered
positions over one lag either side), on its last ``predict_lags`` displacements and its
filtered velocity (a recursive least squares per output, forgetting
``forgetting`` per sample), learning each infant's stroke as the
session runs: nothing from the future, nothing from other trials. Until it
has learned, it predicts with the damped velocity.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.wire.frames import Vec3
from trajectories.errors import InputError

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class FilterParams:
    """The gates and the Kalman filter of the ankle (camera-plane metres, seconds)."""

    min_confidence: float = 0.5  # samples below are rejected (DeepLabCut-Live's usual p-cutoff is 0.5-0.9)
    jump_m: float = 0.05  # m beyond the prediction (plus max_speed * dt) a measurement is an outlier
    max_speed: float = 1.0  # m/s, fastest plausible ankle (the synthetic trials peak at 0.4 m/s)
    reacquire_after: int = 4  # consecutive jump rejections after which the track restarts on the measurement
    accel_psd: float = 4.0  # (m/s^2)^2 s, white-noise acceleration spectral density of the motion model
    meas_sd_m: float = 0.0015  # m, measurement noise (about one pixel at the trials' 1-2 mm per pixel)
    max_horizon_s: float = 1.0  # s, longest prediction (a longer one is a guess, not a prediction)
    # s: the predicted velocity decays with this time constant, so a horizon h moves tau*(1-exp(-h/tau)) * v.
    # An ankle stroke lasts 0.2-0.6 s and its onset is unforeseeable: straight constant-velocity
    # extrapolation 0.16 s ahead gains nothing on the 13 trials (error ratio 1.0x), 0.1 s damping 1.44x
    # (`python -m bench live`); at the pid's 0.58 s straight extrapolation is 7x worse, damped it is bounded.
    velocity_tau_s: float = 0.1  # (the predictor's start: its velocity weight begins as this damped gain)
    predict_lags: int = 6  # past displacements the predictor regresses on
    predict_lag_s: float = 1.0 / 30.0  # s between them (one video frame)
    # per update; about 1/(1 - f) = 200 samples (7 s) of memory: a few strokes, and a change of kicking is
    # followed within seconds (0.99 and 0.998 flew the 13 trials within 1 % of it)
    forgetting: float = 0.995
    # s, first-order smoothing of the predicted offset: unsmoothed, the prediction is twice as rough frame to
    # frame as the ankle, the guard shaped about 80 % of the setpoints and the mirror gained 1.18x; with 0.1 s,
    # 25 % and 1.26x (mellinger, 13 trials; 0.15 s: 1.21x)
    predict_smooth_s: float = 0.1
    # s, the same smoothing of the predicted velocity (the mirror's feedforward in z). None is best: on the tuning
    # half of the trials (bench_live.MIRROR_TUNE, mellinger) the mirror gained 1.56x unsmoothed, 1.43x with
    # 0.05 s, 1.25x with 0.1 s (a smoothed velocity lags what it was predicted to lead)
    velocity_smooth_s: float = 0.0

    def __post_init__(self) -> None:
        for name, lo, hi in (("min_confidence", 0.0, 1.0), ("jump_m", 1e-4, 10.0), ("max_speed", 1e-3, 100.0),
                             ("accel_psd", 1e-6, 1e6), ("meas_sd_m", 1e-6, 1.0), ("max_horizon_s", 0.0, 5.0),
                             ("velocity_tau_s", 1e-3, 10.0), ("predict_lag_s", 1e-3, 1.0), ("forgetting", 0.9, 1.0),
                             ("predict_smooth_s", 0.0, 1.0), ("velocity_smooth_s", 0.0, 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InputError(f"[filter] {name} = {v!r}: must be within {lo:g}..{hi:g}")
        if not (isinstance(self.reacquire_after, int) and 1 <= self.reacquire_after <= 1000):
            raise InputError(f"[filter] reacquire_after = {self.reacquire_after!r}: an integer within 1..1000")
        if not (isinstance(self.predict_lags, int) and 0 <= self.predict_lags <= 30):
            raise InputError(f"[filter] predict_lags = {self.predict_lags!r}: an integer within 0..30")


@dataclass(frozen=True)
class Estimate:
    """What the pipeline made of one sample (camera-plane metres unless named lab)."""

    accepted: bool
    reason: str | None  # why rejected: "confidence" | "jump"; None when accepted
    measured: Vec2  # m, the sample's position
    filtered: Vec2 | None  # m, the filter's position at the capture time (None before the first accepted sample)
    velocity: Vec2 | None  # m/s
    predicted: Vec2 | None  # m, the filtered position predicted ``horizon`` ahead per axis
    reacquired: bool = False  # the track restarted on this measurement
    predicted_velocity: Vec2 | None = None  # m/s, the ankle's velocity predicted for the same instant
    predicted_acceleration: Vec2 | None = None  # m/s^2, its acceleration then


P0 = 1e3  # the predictor's starting covariance: its start (the damped velocity) is a guess, quickly replaced
P_TRACE_MAX = 1e6  # bound on its covariance's trace: forgetting on a still ankle would grow it without end
MAX_ANKLE_ACCEL_MPS2 = 20.0  # m/s^2, bound on a predicted acceleration (the 13 trials' frame-to-frame peak: 14)


class AxisPredictor:
    """One axis of the ankle predicted ``h`` s ahead: recursive least squares on its recent displacements.

    Features of a sample at t: the displacements ``f(t) - f(t - i * predict_lag_s)`` for i = 1..n of the
    filtered position (interpolated in its history) and the filtered velocity; targets: ``f(t + h) - f(t)``
    and the velocity at t + h, ``(f(t + h + d) - f(t + h - d)) / 2d`` with d = ``predict_lag_s``, and the
    acceleration then (the second central difference; unsmoothed, bounded by MAX_ANKLE_ACCEL_MPS2) (the filter's
    own velocity lags a stroke's turn: 2x the error at 0.05 s, tests/test_live_pipeline.py), each learned once
    the history covers it (its own covariance: the displacement is learned at t + h, as before the velocity
    output, not one lag later). The offset is bounded by ``max_speed * h``, the velocity by ``max_speed``
    (no ankle moves faster), smoothed with ``predict_smooth_s`` and ``velocity_smooth_s``.
    """

    def __init__(self, params: FilterParams) -> None:
        self.params = params
        m = params.predict_lags + 1
        self.w: list[float] | None = None  # displacement weights: lags (dimensionless), then velocity (s)
        self.wv: list[float] | None = None  # velocity weights: lags (1/s), then velocity (dimensionless)
        self.wa: list[float] | None = None  # acceleration weights: lags (1/s^2), then velocity (1/s)
        self.P = [[P0 if i == j else 0.0 for j in range(m)] for i in range(m)]  # the displacement's covariance
        # the velocity's and the acceleration's: the same features learned at the same instants, so one covariance
        # (its update does not depend on the target)
        self.Pv = [[P0 if i == j else 0.0 for j in range(m)] for i in range(m)]
        self.updates = 0
        self.restart()

    def restart(self) -> None:
        """Forget the history (the track restarted elsewhere); keep what was learned."""
        self._t: list[float] = []  # s, capture times of the history
        self._f: list[float] = []  # m, filtered positions
        self._pending: deque[tuple[float, list[float], float]] = deque()  # (t + h, features, f(t))
        self._pending_v: deque[tuple[float, list[float]]] = deque()  # (t + h, features): velocity's, acceleration's
        self.offset = 0.0  # m, the smoothed offset of the last prediction
        self.velocity = 0.0  # m/s, the smoothed velocity predicted by the last prediction
        self.acceleration = 0.0  # m/s^2, the acceleration predicted by the last prediction

    def _at(self, t: float) -> float:
        ts, fs = self._t, self._f
        if t <= ts[0]:
            return fs[0]
        k = bisect_left(ts, t)
        if k >= len(ts):
            return fs[-1]
        t0, t1 = ts[k - 1], ts[k]
        return fs[k - 1] + (fs[k] - fs[k - 1]) * (t - t0) / (t1 - t0)

    def _update(self, ws: list[list[float]], P: list[list[float]], x: list[float], ys: list[float]
                ) -> list[list[float]]:
        """Return each of weights ``ws`` one recursive least-squares step towards its ``ys`` from features ``x``.

        The outputs share ``P`` (updated in place); forgetting as configured; its trace is bounded by P_TRACE_MAX.
        """
        px = [sum(a * b for a, b in zip(row, x, strict=True)) for row in P]
        inv = 1.0 / (self.params.forgetting + sum(a * b for a, b in zip(x, px, strict=True)))
        es = [y - sum(a * b for a, b in zip(w, x, strict=True)) for w, y in zip(ws, ys, strict=True)]
        k = [v * inv for v in px]
        c = 1.0 / self.params.forgetting
        for row, ki in zip(P, k, strict=True):
            row[:] = [(a - ki * b) * c for a, b in zip(row, px, strict=True)]
        trace = sum(P[i][i] for i in range(len(x)))
        if trace > P_TRACE_MAX:
            c = P_TRACE_MAX / trace
            for row in P:
                row[:] = [a * c for a in row]
        return [[a + b * e for a, b in zip(w, k, strict=True)] for w, e in zip(ws, es, strict=True)]

    def _learn(self, t: float) -> None:
        """Learn from every queued prediction whose target instant the history now covers (at ``t``)."""
        assert self.w is not None and self.wv is not None and self.wa is not None  # step sets them first
        while self._pending and self._pending[0][0] <= t:
            t_target, x_old, f_old = self._pending.popleft()
            (self.w,) = self._update([self.w], self.P, x_old, [self._at(t_target) - f_old])
            self.updates += 1
        d = self.params.predict_lag_s  # the targets: the central differences over one lag either side
        while self._pending_v and self._pending_v[0][0] + d <= t:
            t_target, x_old = self._pending_v.popleft()
            before, at, after = self._at(t_target - d), self._at(t_target), self._at(t_target + d)
            self.wv, self.wa = self._update([self.wv, self.wa], self.Pv, x_old,
                                            [(after - before) / (2.0 * d), (after - 2.0 * at + before) / (d * d)])

    def step(self, t: float, f: float, v: float, h: float, start_gain: float) -> float:
        """Return the position (m) predicted ``h`` s after ``t`` from filtered ``f`` (m) and ``v`` (m/s).

        ``start_gain`` (s): the velocity weight the predictor starts with (the damped velocity's). The velocity
        predicted for the same instant is left in ``self.velocity`` (m/s).
        """
        p = self.params
        h = min(h, p.max_horizon_s)
        if self._t and t <= self._t[-1]:  # a repeated or reordered capture time: nothing new to learn
            return f + self.offset
        dt = t - self._t[-1] if self._t else 0.0
        self._t.append(t)
        self._f.append(f)
        if self.w is None or self.wv is None or self.wa is None:
            self.w = [0.0] * p.predict_lags + [start_gain]
            self.wv = [0.0] * p.predict_lags + [math.exp(-h / p.velocity_tau_s)]
            self.wa = [0.0] * (p.predict_lags + 1)
        self._learn(t)
        x = [f - self._at(t - i * p.predict_lag_s) for i in range(1, p.predict_lags + 1)]
        x.append(v)
        keep = t - (p.max_horizon_s + (p.predict_lags + 1) * p.predict_lag_s + 1.0)
        while len(self._t) > 2 and self._t[1] < keep:
            del self._t[0], self._f[0]
        if h <= 0.0:
            self.offset, self.velocity, self.acceleration = 0.0, v, 0.0
            return f
        self._pending.append((t + h, x, f))
        self._pending_v.append((t + h, x))
        bound = p.max_speed * h
        raw = min(max(sum(wi * xi for wi, xi in zip(self.w, x, strict=True)), -bound), bound)
        raw_v = min(max(sum(wi * xi for wi, xi in zip(self.wv, x, strict=True)), -p.max_speed), p.max_speed)
        a_max = MAX_ANKLE_ACCEL_MPS2
        self.acceleration = min(max(sum(wi * xi for wi, xi in zip(self.wa, x, strict=True)), -a_max), a_max)
        tau, tau_v = p.predict_smooth_s, p.velocity_smooth_s
        self.offset += (raw - self.offset) * (1.0 if tau <= 0.0 or dt >= tau else dt / tau)
        self.velocity += (raw_v - self.velocity) * (1.0 if tau_v <= 0.0 or dt >= tau_v else dt / tau_v)
        return f + self.offset


class AnkleFilter:
    """Gates and a constant-velocity Kalman filter (state x, vx, z, vz) on the source's capture times.

    The filter is filterpy's ``KalmanFilter(dim_x=4, dim_z=2)`` with F, Q (``Q_discrete_white_noise``),
    H and R block-diagonal per axis and a diagonal start: its covariance stays block-diagonal, and both
    axes share one 2x2 block (same dt, Q, R and start). So it is written out here for that block, in
    scalar math, with filterpy's own Joseph-form update: filterpy's generic 4x4 matrix path cost
    0.3 ms per sample, the pipeline's largest stage (tests/test_live_pipeline.py pins the two equal).
    """

    def __init__(self, params: FilterParams = FilterParams()) -> None:
        self.params = params
        self.x: tuple[float, float, float, float] | None = None  # m, m/s: x, vx, z, vz
        self.P: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the shared block: var p, cov pv, var v
        self._t: float | None = None  # s, capture time of the filter's state (source clock)
        self._rejections = 0
        self.predictors = (AxisPredictor(params), AxisPredictor(params))  # x, z

    def _start(self, t: float, m: Vec2) -> None:
        self.x = (m[0], 0.0, m[1], 0.0)
        self.P = (self.params.meas_sd_m ** 2, 0.0, self.params.max_speed ** 2)
        self._t, self._rejections = t, 0
        for pr in self.predictors:
            pr.restart()

    def _predict_to(self, t: float) -> None:
        assert self.x is not None and self._t is not None  # step calls this only after _start set both
        dt = t - self._t
        if dt <= 0.0:  # a repeated or reordered capture time: update in place
            return
        q = self.params.accel_psd
        # filterpy's Q_discrete_white_noise(dim=2): q * [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
        a, b, c = 0.25 * dt ** 4 * q, 0.5 * dt ** 3 * q, dt * dt * q
        p00, p01, p11 = self.P
        self.P = (p00 + dt * (2.0 * p01 + dt * p11) + a, p01 + dt * p11 + b, p11 + c)
        x, vx, z, vz = self.x
        self.x = (x + vx * dt, vx, z + vz * dt, vz)
        self._t = t

    def _update(self, m: Vec2) -> None:
        """filterpy's KalmanFilter.update for H = [1, 0] per axis, Joseph form as filterpy computes it."""
        assert self.x is not None
        r = self.params.meas_sd_m ** 2
        p00, p01, p11 = self.P
        s = p00 + r
        k0, k1 = p00 / s, p01 / s
        x, vx, z, vz = self.x
        ex, ez = m[0] - x, m[1] - z
        self.x = (x + k0 * ex, vx + k1 * ex, z + k0 * ez, vz + k1 * ez)
        i0 = 1.0 - k0
        self.P = (i0 * i0 * p00 + k0 * k0 * r,
                  i0 * (p01 - k1 * p00) + k0 * k1 * r,
                  k1 * k1 * p00 - 2.0 * k1 * p01 + p11 + k1 * k1 * r)

    def step(self, t: float, m: Vec2, confidence: float, horizon: Vec2) -> Estimate:
        """Return the Estimate of a measurement ``m`` (m) captured at ``t`` (s), predicted ``horizon`` (s) ahead."""
        p = self.params
        if confidence < p.min_confidence:
            return self._estimate(False, "confidence", m, horizon)
        if self.x is None:
            self._start(t, m)
            return self._estimate(True, None, m, horizon, t)
        assert self._t is not None  # _start sets it with x
        dt = max(t - self._t, 0.0)
        self._predict_to(t)
        x = self.x
        assert x is not None
        if math.hypot(m[0] - x[0], m[1] - x[2]) > p.jump_m + p.max_speed * dt:
            self._rejections += 1
            if self._rejections < p.reacquire_after:
                return self._estimate(False, "jump", m, horizon)
            self._start(t, m)
            return self._estimate(True, None, m, horizon, t, reacquired=True)
        self._rejections = 0
        self._update(m)
        return self._estimate(True, None, m, horizon, t)

    def _estimate(self, accepted: bool, reason: str | None, m: Vec2, horizon: Vec2,
                  t: float | None = None, reacquired: bool = False) -> Estimate:
        """Return the Estimate; ``t`` (s) given for an accepted sample: the predictors learn from it."""
        if self.x is None:
            return Estimate(accepted, reason, m, None, None, None, reacquired)
        px, vx, pz, vz = self.x
        prx, prz = self.predictors
        if t is None:  # a rejected sample: the last prediction's offset, on the filter's state
            return Estimate(accepted, reason, m, (px, pz), (vx, vz), (px + prx.offset, pz + prz.offset), reacquired,
                            (prx.velocity, prz.velocity), (prx.acceleration, prz.acceleration))
        predicted = (prx.step(t, px, vx, horizon[0], self.gain(horizon[0])),
                     prz.step(t, pz, vz, horizon[1], self.gain(horizon[1])))
        return Estimate(accepted, reason, m, (px, pz), (vx, vz), predicted, reacquired, (prx.velocity, prz.velocity),
                        (prx.acceleration, prz.acceleration))

    def gain(self, horizon: float) -> float:
        """Return the seconds of velocity a prediction ``horizon`` s ahead adds (damped, bounded)."""
        tau = self.params.velocity_tau_s
        h = min(max(horizon, 0.0), self.params.max_horizon_s)
        return tau * (1.0 - math.exp(-h / tau))


@dataclass(frozen=True)
class Placement:
    """The paper's mapping, causal: the first accepted position lands on the origin; displacements are scaled."""

    origin: Vec3  # m, lab frame
    scale: float
    first: Vec2  # m, camera plane: the first accepted measurement

    def lab(self, p: Vec2) -> Vec3:
        """Return the lab-frame point (m) of camera-plane point ``p`` (x -> lab x, up -> lab z)."""
        s = self.scale
        o, f = self.origin, self.first
        return (o[0] + s * (p[0] - f[0]), o[1], o[2] + s * (p[1] - f[1]))


_DELAYS: dict[tuple, tuple[float, float]] = {}
FEEDFORWARD_AXES = (False, True)  # (x, z): the axes whose mirror setpoints carry the predicted velocity, acceleration


def position_only_delay(profile: Any, controller: str, fps: float) -> tuple[float, float]:
    """Return the in-process emulator's lag (s, x and z) behind setpoints that carry positions only.

    The horizon the live prediction needs: a live session sends positions without velocity or
    acceleration, and a controller that uses them (mellinger, lee) answers positions alone far later
    than the delay `hil.replay.tracking.emulator_model` identifies with them (mellinger: x 0.46 s and
    z 0.26 s against 0.13 s and 0.02 s, measured with the same chirp). Identified once per process.
    """
    # lazy: loads numba and the flight stack, which the pipeline does not need at import
    from firmware_model.crazyflie.simulator import simulate_track
    from hil.batch.simulate import estimate_model, vehicle_params  # lazy: the flight stack, as above
    from hil.replay.delay import AXIS_INDEX, chirp  # lazy: only this identification needs the chirp
    from hil.scoring.metrics import lag  # lazy: scoring, which the per-sample path never needs

    params = vehicle_params(profile)
    key = (params, tuple(sorted(profile.estimate.items())), str(controller), round(float(fps), 6))
    if key not in _DELAYS:
        t, u = chirp(fps)
        out = []
        for axis in ("x", "z"):
            k = AXIS_INDEX[axis]
            pos = np.zeros((t.size, 3))
            pos[:, 2] = 1.0
            pos[:, k] += u
            flown = simulate_track(params, str(controller), t, pos, estimate=estimate_model(profile))
            out.append(max(lag(t, u, np.asarray(flown.pos)[:, k] - pos[0, k]), 0.0))
        _DELAYS[key] = (out[0], out[1])
    return _DELAYS[key]


def mirror_delay(profile: Any, controller: str, fps: float) -> tuple[tuple[float, float], tuple[bool, bool]]:
    """Return the mirror's horizon delay (s, x and z) and which axes' setpoints carry feedforward.

    With a controller that uses feedforward (mellinger, lee) z carries the ankle's predicted velocity and
    acceleration (`hil.live.rules.Mirror`), and the vehicle answers it far sooner (mellinger z 0.02 s,
    identified with feedforward by `hil.replay.tracking.emulator_model`, against 0.26 s behind positions
    alone): z is predicted only that far ahead. x stays position only, predicted by `position_only_delay`: a
    velocity in x made the mirror worse even from a perfect prediction (mellinger, `python -m bench live
    --mirror`). pid ignores feedforward (crazyflie-firmware position_controller_pid.c): both axes position only.
    """
    from firmware_model.crazyflie.controllers import get_controller  # lazy: the flight stack, as above
    from hil.replay.tracking import emulator_model  # lazy: the flight stack, as above

    x, z = position_only_delay(profile, controller, fps)
    if not get_controller(str(controller)).uses_feedforward:
        return (max(x, 0.0), max(z, 0.0)), (False, False)
    z_ff = float(emulator_model(profile, str(controller), fps).delay_s["z"])
    return (max(x, 0.0), max(z_ff, 0.0)), FEEDFORWARD_AXES
