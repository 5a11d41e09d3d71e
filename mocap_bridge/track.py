"""One rigid body's track: a filterpy Kalman filter with outlier gating, coasting and loss.

State: position and velocity per axis (constant-velocity model, the three axes
as the columns of one filterpy filter of 2 states; see ``Track.__init__``),
lab frame. Process noise: white acceleration of spectral density
``accel_psd`` (m^2/s^3), discretised exactly for each step's dt (Bar-Shalom,
*Estimation with Applications to Tracking*, sec. 6.2.2: Q = q [[dt^3/3,
dt^2/2], [dt^2/2, dt]] per axis). dt comes from the samples' own timestamps,
so jitter and dropped frames are modelled rather than assumed away.
Measurement noise R = noise_m^2 I (mocap position noise).

Gating: a sample whose innovation has squared Mahalanobis distance
y^T S^-1 y above ``gate_chi2`` (chi-square, 3 dof; 25 is p ~ 1.7e-5) is
rejected: a marker swap or a reflection makes the rigid body jump by
centimetres while S is millimetres. A rejected sample or a missing frame
makes the track *coast* (prediction only, covariance growing); after
``lost_after_s`` without an accepted sample (profile failsafe
``mocap_timeout_s``, 0.2 s) the track is *lost* and the next sample starts
a new one, which must pass the gate ``confirm_n`` times in a row before it is
*tracking* again (one stray sample cannot become the track). Each new track
increments ``reset_counter`` (MAVLink ODOMETRY's discontinuity counter).

Predictions never mutate the filter (the CV model composes exactly:
F(a)F(b) = F(a+b), and so does its Q), so coasting outputs asked for at any
time cannot corrupt the next update.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

from firmware_model.wire.frames import Vec3
from firmware_model.wire.pose import PoseSample
from trajectories.errors import InputError


class KalmanStep(str, enum.Enum):
    """How a track's measurement update is computed (both give filterpy's numbers, tests/test_mocap_track.py)."""

    CLOSED_FORM = "closed-form"  # filterpy's update written out for H = [1, 0] and a 2x2 P: scalar Python, ~2 us
    FILTERPY = "filterpy"  # filterpy's KalmanFilter.update itself, the reference (~12 us hot, ~65 us cold)


class TrackStatus(str, enum.Enum):
    """What a track's estimate is worth to the vehicle."""

    ACQUIRING = "acquiring"  # new track, not yet confirmed: not sent to the vehicle
    TRACKING = "tracking"  # the latest sample was accepted
    COASTING = "coasting"  # prediction only: samples missing or rejected, younger than lost_after_s
    LOST = "lost"  # nothing accepted for lost_after_s: the vehicle must not fly on it


@dataclass(frozen=True)
class FilterConfig:
    """Tuning of every track; defaults fit a Crazyflie in an OptiTrack volume.

    noise_m : mocap position noise, std per axis (m); OptiTrack residuals are sub-millimetre.
    accel_psd : white-acceleration spectral density q (m^2/s^3). 5 keeps a 31 m/s^2
        sinusoid (4x the profile's max_accel) inside the gate at 120 Hz with no
        false rejection; its velocity error is 0.9x that of raw differencing at
        0.5 mm noise and 0.35x at 2 mm (tests/test_mocap_track.py pins both).
    gate_chi2 : rejection threshold on the squared Mahalanobis distance (3 dof).
    lost_after_s : no accepted sample for this long (sample time) -> lost (profile mocap_timeout_s).
    confirm_n : consecutive gated samples that confirm a new track.
    init_vel_std : velocity std of a new track (m/s): the body may be moving when found.
    step : ``KalmanStep`` of the measurement update (the closed form by default; filterpy's own for comparison).
    """

    noise_m: float = 0.0005
    accel_psd: float = 5.0
    gate_chi2: float = 25.0
    lost_after_s: float = 0.2
    confirm_n: int = 3
    init_vel_std: float = 2.0
    step: KalmanStep = KalmanStep.CLOSED_FORM

    def __post_init__(self) -> None:
        if not isinstance(self.step, KalmanStep):
            choices = ", ".join(k.value for k in KalmanStep)
            raise InputError(f"mocap filter: step: {self.step!r}: choose from {choices}")
        for name in ("noise_m", "accel_psd", "gate_chi2", "lost_after_s", "init_vel_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"mocap filter: {name}: must be a positive number, got {v!r}")
        if not (isinstance(self.confirm_n, int) and self.confirm_n >= 1):
            raise InputError(f"mocap filter: confirm_n: must be an integer >= 1, got {self.confirm_n!r}")


Mat3 = tuple[Vec3, Vec3, Vec3]


@dataclass
class TrackEstimate:
    """The filtered state of one body at one instant (read it, do not write it).

    Not frozen: a frozen dataclass sets each of its 11 fields through ``object.__setattr__``, ~2 us per
    estimate, one estimate per mocap sample (3,600/s at 10 bodies x 360 Hz); nothing writes one after
    ``Track`` made it.

    t : instant of the estimate (s, the samples' clock).
    pos, vel : lab frame, z up (m, m/s).
    quat : latest accepted attitude (w, x, y, z), passed through unfiltered.
    pos_cov, vel_cov : 3x3 covariances (m^2, m^2/s^2), lab frame.
    status : ``TrackStatus``.
    age_s : t minus the time of the latest accepted sample (s).
    accepted : True when this estimate is the update of a sample (not a prediction).
    reset_counter : number of tracks started before this one (wraps at 256 on MAVLink).
    quality : 0..100, MAVLink ODOMETRY quality (100 fresh, falling to 0 at loss).
    """

    t: float
    pos: Vec3
    vel: Vec3
    quat: tuple[float, float, float, float]
    pos_cov: Mat3
    vel_cov: Mat3
    status: TrackStatus
    age_s: float
    accepted: bool
    reset_counter: int
    quality: int


def _inv1(S: np.ndarray) -> np.ndarray:
    # filterpy's documented ``inv`` hook: per axis the innovation covariance is 1x1, so its inverse is a division
    # (np.linalg.inv costs ~15 us of call overhead per sample)
    return 1.0 / S


_Rows = list  # [[px, py, pz], [vx, vy, vz]] (m, m/s): the filter state as Python floats, rows as filterpy's x
_Cov2 = list  # [[p_pp, p_pv], [p_vp, p_vv]] (m^2, m^2/s, m^2/s^2): the per-axis 2x2 covariance


def _closed_form_update(x: _Rows, P: _Cov2, y: Vec3, r: float) -> tuple[_Rows, _Cov2]:
    """Return filterpy's posterior (x, P) for prior ``x``, ``P``, innovation ``y`` and R = ``r``, in scalar Python.

    filterpy's ``KalmanFilter.update`` with H = [1, 0] per axis: S = P_pp + r, K = P H^T / S,
    x += K y, and the Joseph form P = (I - K H) P (I - K H)^T + K r K^T, here expanded term by term.
    """
    (a, b), (c, d) = P
    k0 = a / (a + r)
    k1 = c / (a + r)
    (px, py, pz), (vx, vy, vz) = x
    y0, y1, y2 = y
    x_post = [[px + k0 * y0, py + k0 * y1, pz + k0 * y2], [vx + k1 * y0, vy + k1 * y1, vz + k1 * y2]]
    g = 1.0 - k0
    a0, a1 = g * a, g * b  # (I - K H) P, first row
    c0, c1 = c - k1 * a, d - k1 * b  # ... second row
    rk0, rk1 = r * k0, r * k1
    return x_post, [[a0 * g + rk0 * k0, a1 - a0 * k1 + rk0 * k1], [c0 * g + rk1 * k0, c1 - c0 * k1 + rk1 * k1]]


class Track:
    """Filter one body's pose samples; feed ``update``, ask ``predict`` between samples.

    The prediction, the gate and the estimate are scalar Python on the filter's state (``_x``, ``_P``);
    so is the measurement update by default (``_closed_form_update``: filterpy's equations written out,
    equal to its step to rounding, tests/test_mocap_track.py). With ``step=filterpy`` the update is
    filterpy's ``KalmanFilter.update`` on numpy arrays, read back after each update: numpy on 2x2 and 2x3
    arrays costs ~1 us of call overhead per operation, several times that when the caches are cold
    between two samples of a 360 Hz stream (bench/bench_bridge.py, "stages").
    """

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.config = config or FilterConfig()
        c = self.config
        # The three axes are independent and identical (same F, Q, isotropic R, same initial P), so the 6-state
        # filter's covariance is always P2 (x) I3: one filterpy filter of (position, velocity) carries the three
        # axes as the three columns of its 2x3 state, sharing the 2x2 P. Same estimates as the 6x6 filter,
        # a third of the matrix work, and no 3x3 inverse.
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[c.noise_m**2]])
        kf.inv = _inv1
        self._kf = kf
        self._r = c.noise_m**2  # R per axis (m^2)
        self._x: _Rows = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        self._P: _Cov2 = [[c.noise_m**2, 0.0], [0.0, c.init_vel_std**2]]
        self._q_cache: tuple[float, float, float, float] = (math.nan, 0.0, 0.0, 0.0)  # dt, Q_pp, Q_pv, Q_vv
        self._started = False
        self._t = -math.inf  # time of the latest accepted sample
        self._quat = (1.0, 0.0, 0.0, 0.0)
        self._confirmed = 0
        self.reset_counter = -1  # the first track is number 0
        self.status = TrackStatus.LOST
        self.counts = {"accepted": 0, "rejected": 0, "stale": 0, "tracks": 0}

    # -- the model ---------------------------------------------------------
    def _prior(self, dt: float) -> tuple[_Rows, _Cov2]:
        """Return x = F x, P = F P F^T + Q for a step of ``dt`` s (F = [[1, dt], [0, 1]] per axis)."""
        cached_dt, q_pp, q_pv, q_vv = self._q_cache
        if dt != cached_dt:  # a fixed-rate source repeats its dt, so the last Q is kept
            q = self.config.accel_psd
            q_pp, q_pv, q_vv = q * dt**3 / 3.0, q * dt**2 / 2.0, q * dt
            self._q_cache = (dt, q_pp, q_pv, q_vv)
        (px, py, pz), (vx, vy, vz) = self._x
        (a, b), (c, d) = self._P
        a1, b1 = a + dt * c, b + dt * d  # first row of F P
        x = [[px + dt * vx, py + dt * vy, pz + dt * vz], [vx, vy, vz]]
        return x, [[a1 + b1 * dt + q_pp, b1 + q_pv], [c + d * dt + q_pv, d + q_vv]]

    def _start(self, s: PoseSample) -> TrackEstimate:
        c = self.config
        kf = self._kf
        self._x = [list(s.pos), [0.0, 0.0, 0.0]]  # rows position, velocity; columns the lab axes
        self._P = [[c.noise_m**2, 0.0], [0.0, c.init_vel_std**2]]
        kf.x = np.array(self._x)
        kf.P = np.array(self._P)
        self._started = True
        self._t = s.t
        self._quat = s.quat
        self._confirmed = 1
        self.reset_counter += 1
        self.counts["tracks"] += 1
        self.counts["accepted"] += 1
        self.status = TrackStatus.TRACKING if c.confirm_n <= 1 else TrackStatus.ACQUIRING
        return self._estimate(s.t, self._x, self._P, accepted=True)

    def _estimate(self, t: float, x: _Rows, P: _Cov2, *, accepted: bool) -> TrackEstimate:
        age = t - self._t
        if age < 0.0:
            age = 0.0
        status = self.status
        if status is TrackStatus.LOST:
            quality = 0
        elif status is TrackStatus.ACQUIRING:
            quality = 50
        elif age == 0.0:  # the update of a sample: the formula below gives 100, without its four calls
            quality = 100
        else:
            quality = max(1, min(100, int(round(100.0 * (1.0 - age / self.config.lost_after_s)))))
        p, v = P[0][0], P[1][1]
        # positional, in the field order (t, pos, vel, quat, pos_cov, vel_cov, status, age_s, accepted,
        # reset_counter, quality): keywords cost a dict's worth per estimate
        return TrackEstimate(t, tuple(x[0]), tuple(x[1]), self._quat,
                             ((p, 0.0, 0.0), (0.0, p, 0.0), (0.0, 0.0, p)),
                             ((v, 0.0, 0.0), (0.0, v, 0.0), (0.0, 0.0, v)),
                             status, age, accepted, self.reset_counter, quality)

    # -- the public surface ------------------------------------------------
    def update(self, s: PoseSample) -> TrackEstimate | None:
        """Return the estimate after sample ``s`` (accepted or gated out), or None for a stale sample.

        A sample older than the latest accepted one is stale (reordered or
        duplicated) and ignored, unless the clock went back by more than
        ``lost_after_s``: the publisher restarted, and a new track begins.
        """
        c = self.config
        dt = s.t - self._t
        if not self._started or self.status is TrackStatus.LOST or dt > c.lost_after_s:
            return self._start(s)
        if dt <= 0.0:
            if dt < -c.lost_after_s:
                return self._start(s)
            self.counts["stale"] += 1
            return None
        x_prior, P_prior = self._prior(dt)
        (px, py, pz) = x_prior[0]
        mx, my, mz = s.pos
        y0, y1, y2 = mx - px, my - py, mz - pz
        d2 = (y0 * y0 + y1 * y1 + y2 * y2) / (P_prior[0][0] + self._r)  # y^T S^-1 y with S = (P_pp + R) I3
        if d2 > c.gate_chi2:
            self.counts["rejected"] += 1
            if self.status is TrackStatus.ACQUIRING:
                # an unconfirmed track that the next sample contradicts: trust the newer one
                return self._start(s)
            self.status = TrackStatus.COASTING
            return self._estimate(s.t, x_prior, P_prior, accepted=False)
        if c.step is KalmanStep.CLOSED_FORM:
            x, P = _closed_form_update(x_prior, P_prior, (y0, y1, y2), self._r)
        else:
            # the prior is computed above for the gate; hand it to filterpy rather than predicting twice
            kf = self._kf
            kf.x = np.array(x_prior)
            kf.P = np.array(P_prior)
            kf.update(np.array((s.pos,)), H=kf.H)  # H given: filterpy takes the 1x3 z (one column per axis) as is
            x = kf.x.tolist()
            P = kf.P.tolist()
        self._x, self._P = x, P
        self._t = s.t
        self._quat = s.quat
        self.counts["accepted"] += 1
        self._confirmed += 1
        if not (self.status is TrackStatus.ACQUIRING and self._confirmed < c.confirm_n):
            self.status = TrackStatus.TRACKING
        return self._estimate(s.t, x, P, accepted=True)

    def predict(self, t: float) -> TrackEstimate | None:
        """Return the coasted estimate at time ``t`` (no sample), or None before the first sample.

        Marks the track coasting, or lost once ``t`` is more than
        ``lost_after_s`` past the latest accepted sample.
        """
        if not self._started:
            return None
        dt = t - self._t
        if dt > self.config.lost_after_s:
            self.status = TrackStatus.LOST
        elif self.status is TrackStatus.TRACKING:
            self.status = TrackStatus.COASTING
        if dt <= 0.0:
            return self._estimate(self._t, self._x, self._P, accepted=False)
        x, P = self._prior(dt)
        return self._estimate(t, x, P, accepted=False)
