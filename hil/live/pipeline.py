"""The causal pipeline of `hil live`, one pose sample at a time: gates, Kalman filter, prediction, placement.

    sample -> confidence gate -> jump gate -> Kalman filter (constant velocity, filterpy's, per axis)
           -> prediction ahead by the horizon (source latency + the vehicle's identified delay), velocity damped
           -> placement into the lab (the paper's mapping: origin + scale * (p - p_first))

Everything before the guard; `hil.live.session` passes the result through
`safety.guard.Guard` (the only road to the vehicle). No future is used: each
output depends on the samples received so far.

The jump gate compares a measurement with the filter's prediction for its
capture time; the allowed distance grows with the time since the last
accepted sample (``jump_m + max_speed * dt``), and after ``reacquire_after``
rejections in a row the track re-starts on the measurement (the ankle really
is there: a gate must not lose the infant for good).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
    velocity_tau_s: float = 0.1

    def __post_init__(self) -> None:
        for name, lo, hi in (("min_confidence", 0.0, 1.0), ("jump_m", 1e-4, 10.0), ("max_speed", 1e-3, 100.0),
                             ("accel_psd", 1e-6, 1e6), ("meas_sd_m", 1e-6, 1.0), ("max_horizon_s", 0.0, 5.0),
                             ("velocity_tau_s", 1e-3, 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InputError(f"[filter] {name} = {v!r}: must be within {lo:g}..{hi:g}")
        if not (isinstance(self.reacquire_after, int) and 1 <= self.reacquire_after <= 1000):
            raise InputError(f"[filter] reacquire_after = {self.reacquire_after!r}: an integer within 1..1000")


@dataclass(frozen=True)
class Estimate:
    """What the pipeline made of one sample (camera-plane metres unless named lab)."""

    accepted: bool
    reason: str | None  # why rejected: "confidence" | "jump"; None when accepted
    measured: Vec2  # m, the sample's position
    filtered: Vec2 | None  # m, the filter's position at the capture time (None before the first accepted sample)
    velocity: Vec2 | None  # m/s
    predicted: Vec2 | None  # m, filtered + velocity * horizon per axis
    reacquired: bool = False  # the track restarted on this measurement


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

    def _start(self, t: float, m: Vec2) -> None:
        self.x = (m[0], 0.0, m[1], 0.0)
        self.P = (self.params.meas_sd_m ** 2, 0.0, self.params.max_speed ** 2)
        self._t, self._rejections = t, 0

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
            return self._estimate(True, None, m, horizon)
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
            return self._estimate(True, None, m, horizon, reacquired=True)
        self._rejections = 0
        self._update(m)
        return self._estimate(True, None, m, horizon)

    def _estimate(self, accepted: bool, reason: str | None, m: Vec2, horizon: Vec2,
                  reacquired: bool = False) -> Estimate:
        if self.x is None:
            return Estimate(accepted, reason, m, None, None, None, reacquired)
        px, vx, pz, vz = self.x
        gx, gz = self.gain(horizon[0]), self.gain(horizon[1])
        return Estimate(accepted, reason, m, (px, pz), (vx, vz), (px + vx * gx, pz + vz * gz), reacquired)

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
