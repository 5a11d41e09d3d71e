"""One rigid body's track: a filterpy Kalman filter with outlier gating, coasting and loss.

State: position and velocity per axis (6 states, constant-velocity model),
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

from firmware_model.wire.pose import PoseSample
from trajectories.errors import InputError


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
    """

    noise_m: float = 0.0005
    accel_psd: float = 5.0
    gate_chi2: float = 25.0
    lost_after_s: float = 0.2
    confirm_n: int = 3
    init_vel_std: float = 2.0

    def __post_init__(self) -> None:
        for name in ("noise_m", "accel_psd", "gate_chi2", "lost_after_s", "init_vel_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"mocap filter: {name}: must be a positive number, got {v!r}")
        if not (isinstance(self.confirm_n, int) and self.confirm_n >= 1):
            raise InputError(f"mocap filter: confirm_n: must be an integer >= 1, got {self.confirm_n!r}")


Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


@dataclass(frozen=True)
class TrackEstimate:
    """The filtered state of one body at one instant.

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


_EYE6 = np.eye(6)
_SHIFT = np.eye(6, k=3)  # position += dt * velocity
_PP = np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
_PV = np.eye(6, k=3) + np.eye(6, k=-3)
_VV = np.diag([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])


def _mahalanobis2(y: list[float], S: list[list[float]]) -> float:
    # y^T S^-1 y for a symmetric positive-definite 3x3 S, by its adjugate: np.linalg.solve costs ~20 us here
    (a, b, c), (_, e, f), (_, _, i) = S
    A, B, C = e * i - f * f, c * f - b * i, b * f - c * e
    det = a * A + b * B + c * C
    if not det > 0.0:
        return math.inf
    E, F, I = a * i - c * c, b * c - a * f, a * e - b * b
    y0, y1, y2 = y
    return (A * y0 * y0 + E * y1 * y1 + I * y2 * y2 + 2.0 * (B * y0 * y1 + C * y0 * y2 + F * y1 * y2)) / det


def _inv3(S: np.ndarray) -> np.ndarray:
    # filterpy's documented ``inv`` hook: the innovation covariance is 3x3 symmetric, so its adjugate
    # is a dozen multiplications, where np.linalg.inv pays ~15 us of call overhead per sample
    (a, b, c), (_, e, f), (_, _, i) = S.tolist()
    A, B, C = e * i - f * f, c * f - b * i, b * f - c * e
    det = a * A + b * B + c * C
    if not det > 0.0:
        return np.linalg.inv(S)  # not positive definite: let numpy raise or cope
    E, F, I = a * i - c * c, b * c - a * f, a * e - b * b
    return np.array([[A, B, C], [B, E, F], [C, F, I]]) / det


def _mat3(a: np.ndarray) -> Mat3:
    return tuple(map(tuple, a.tolist()))  # type: ignore[return-value]


class Track:
    """Filter one body's pose samples; feed ``update``, ask ``predict`` between samples."""

    def __init__(self, config: FilterConfig | None = None) -> None:
        self.config = config or FilterConfig()
        c = self.config
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
        kf.R = np.eye(3) * c.noise_m**2
        kf.inv = _inv3
        self._kf = kf
        self._fq_cache: tuple[float, np.ndarray, np.ndarray] = (math.nan, _EYE6, _EYE6)
        self._started = False
        self._t = -math.inf  # time of the latest accepted sample
        self._quat = (1.0, 0.0, 0.0, 0.0)
        self._confirmed = 0
        self.reset_counter = -1  # the first track is number 0
        self.status = TrackStatus.LOST
        self.counts = {"accepted": 0, "rejected": 0, "stale": 0, "tracks": 0}

    # -- the model ---------------------------------------------------------
    def _fq(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        # sums of constant 6x6 masks (np.block per sample cost more than the filter itself), and a fixed-rate
        # source repeats its dt, so the last pair is kept
        cached_dt, F, Q = self._fq_cache
        if dt != cached_dt:
            q = self.config.accel_psd
            F = _EYE6 + dt * _SHIFT
            Q = (q * dt**3 / 3.0) * _PP + (q * dt**2 / 2.0) * _PV + (q * dt) * _VV
            self._fq_cache = (dt, F, Q)
        return F, Q

    def _start(self, s: PoseSample) -> TrackEstimate:
        c = self.config
        kf = self._kf
        kf.x = np.array([[s.pos[0]], [s.pos[1]], [s.pos[2]], [0.0], [0.0], [0.0]])
        kf.P = np.diag([c.noise_m**2] * 3 + [c.init_vel_std**2] * 3)
        self._started = True
        self._t = s.t
        self._quat = s.quat
        self._confirmed = 1
        self.reset_counter += 1
        self.counts["tracks"] += 1
        self.counts["accepted"] += 1
        self.status = TrackStatus.TRACKING if c.confirm_n <= 1 else TrackStatus.ACQUIRING
        return self._estimate(s.t, kf.x, kf.P, accepted=True)

    def _estimate(self, t: float, x: np.ndarray, P: np.ndarray, *, accepted: bool) -> TrackEstimate:
        age = max(0.0, t - self._t)
        lost_after = self.config.lost_after_s
        if self.status is TrackStatus.LOST:
            quality = 0
        elif self.status is TrackStatus.ACQUIRING:
            quality = 50
        else:
            quality = max(1, min(100, int(round(100.0 * (1.0 - age / lost_after)))))
        xf = x.ravel()
        return TrackEstimate(
            t=t,
            pos=(float(xf[0]), float(xf[1]), float(xf[2])),
            vel=(float(xf[3]), float(xf[4]), float(xf[5])),
            quat=self._quat,
            pos_cov=_mat3(P[:3, :3]),
            vel_cov=_mat3(P[3:, 3:]),
            status=self.status,
            age_s=age,
            accepted=accepted,
            reset_counter=self.reset_counter,
            quality=quality,
        )

    # -- the public surface ------------------------------------------------
    def update(self, s: PoseSample) -> TrackEstimate | None:
        """Return the estimate after sample ``s`` (accepted or gated out), or None for a stale sample.

        A sample older than the latest accepted one is stale (reordered or
        duplicated) and ignored, unless the clock went back by more than
        ``lost_after_s``: the publisher restarted, and a new track begins.
        """
        c = self.config
        if not self._started or self.status is TrackStatus.LOST or s.t - self._t > c.lost_after_s:
            return self._start(s)
        dt = s.t - self._t
        if dt <= 0.0:
            if dt < -c.lost_after_s:
                return self._start(s)
            self.counts["stale"] += 1
            return None
        kf = self._kf
        F, Q = self._fq(dt)
        x_prior = F @ kf.x
        P_prior = F @ kf.P @ F.T + Q
        z = np.array([[s.pos[0]], [s.pos[1]], [s.pos[2]]])
        y = (z - x_prior[:3]).ravel().tolist()
        d2 = _mahalanobis2(y, (P_prior[:3, :3] + kf.R).tolist())
        if d2 > c.gate_chi2:
            self.counts["rejected"] += 1
            if self.status is TrackStatus.ACQUIRING:
                # an unconfirmed track that the next sample contradicts: trust the newer one
                return self._start(s)
            self.status = TrackStatus.COASTING
            return self._estimate(s.t, x_prior, P_prior, accepted=False)
        # the prior is computed above for the gate; hand it to filterpy rather than predicting twice
        kf.x, kf.P = x_prior, P_prior
        kf.update(z)
        self._t = s.t
        self._quat = s.quat
        self.counts["accepted"] += 1
        self._confirmed += 1
        if not (self.status is TrackStatus.ACQUIRING and self._confirmed < c.confirm_n):
            self.status = TrackStatus.TRACKING
        return self._estimate(s.t, kf.x, kf.P, accepted=True)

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
            return self._estimate(self._t, self._kf.x, self._kf.P, accepted=False)
        F, Q = self._fq(dt)
        return self._estimate(t, F @ self._kf.x, F @ self._kf.P @ F.T + Q, accepted=False)

    @property
    def last_sample_t(self) -> float:
        """Return the time (s) of the latest accepted sample (-inf before the first)."""
        return self._t
