"""Smoothed ankle position, velocity and acceleration: a Kalman filter + RTS smoother (filterpy).

Why a smoother: digitized ankle positions are whole pixels (about 1 mm) plus a
clicking error of about half a pixel. Differentiating them frame by frame at
30 fps turns a 1 px step into a 0.03-0.04 m/s speed spike and a 1-2 m/s^2
acceleration spike; feedforward and the envelope check need the motion, not
the pixels.

Model, per axis: constant acceleration driven by white jerk (state position,
velocity, acceleration; filterpy ``Q_discrete_white_noise``), position
measured with the noise of the pixel grid: variance px^2/12 (uniform
rounding) + (0.5 px)^2 (clicking), px from the trajectory's ``m_per_px``
metadata or, if absent, estimated from the data's smallest position step.
The jerk intensity ``JERK_PSD`` was chosen on quantized (1.2 mm/px, 0.4 px
clicking error) sine and minimum-jerk kicks at 30 fps
(``tests/test_trajectories_smoothing.py``); with it the speed error stays
under 0.03 m/s on 1.5 Hz sine kicks (0.57 m/s peaks), under 0.1 m/s on
0.25 s minimum-jerk strokes (0.84 m/s peaks, peak kept within 3 %), and a
held posture reads under 0.03 m/s where frame differencing reads up to
0.07 m/s. Larger values follow strokes more tightly but let pixel steps
through; smaller ones flatten 0.2 s strokes.

Speed: the x and z axes share F, Q, H and R, so their covariances are
identical. We run ONE filterpy KalmanFilter whose state is complex, x in the
real part and z in the imaginary part: every filter operation is a real
matrix times the state, so the parts never mix, and the covariance pass is
paid once for both axes. A 3D trajectory's y (lateral) runs through a second
pass of the same filter (in its real part), so x and z are bit for bit those
of a planar trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from trajectories.errors import InputError
from trajectories.trajectory import Trajectory

JERK_PSD = 30.0  # (m/s^3)^2 per Hz: white-jerk intensity of an infant kick (tuned, see module docstring)
CLICK_SD_PX = 0.5  # px, manual digitization error added to the rounding noise
DEFAULT_M_PER_PX = 0.001  # m, when neither metadata nor the data reveal the pixel size


@dataclass(frozen=True, eq=False)
class Smoothed:
    """RTS-smoothed ankle kinematics, one row per sample of the source trajectory."""

    t: np.ndarray  # (n,) s
    x: np.ndarray  # (n,) m
    z: np.ndarray  # (n,) m, up
    vx: np.ndarray  # (n,) m/s
    vz: np.ndarray  # (n,) m/s
    ax: np.ndarray  # (n,) m/s^2
    az: np.ndarray  # (n,) m/s^2
    meas_sd: float  # m, measurement noise the filter assumed
    y: np.ndarray | None = None  # (n,) m, lateral, of a 3D trajectory; None: planar
    vy: np.ndarray | None = None  # (n,) m/s
    ay: np.ndarray | None = None  # (n,) m/s^2

    @property
    def speed(self) -> np.ndarray:
        """Return the speed (m/s): in the x-z plane, or in 3D for a trajectory with y."""
        if self.vy is not None:
            return np.sqrt(self.vx * self.vx + self.vy * self.vy + self.vz * self.vz)
        return np.hypot(self.vx, self.vz)

    @property
    def accel(self) -> np.ndarray:
        """Return the acceleration magnitude (m/s^2): in the x-z plane, or in 3D for a trajectory with y."""
        if self.ay is not None:
            return np.sqrt(self.ax * self.ax + self.ay * self.ay + self.az * self.az)
        return np.hypot(self.ax, self.az)


def pixel_size(traj: Trajectory) -> float:
    """Return the position quantum (m): ``m_per_px`` metadata, else the data's typical smallest step."""
    raw = traj.metadata.get("m_per_px")
    if raw is not None:
        try:
            px = float(raw)
        except ValueError:
            raise InputError(f"{traj.id}: metadata m_per_px: {raw!r} is not a number") from None
        if np.isfinite(px) and px > 0:
            return px
        raise InputError(f"{traj.id}: metadata m_per_px: must be a positive number")
    steps = np.abs(np.concatenate([np.diff(traj.x), np.diff(traj.z)] + ([] if traj.y is None else [np.diff(traj.y)])))
    steps = steps[steps > 1e-9]
    if steps.size == 0:
        return DEFAULT_M_PER_PX
    return float(np.clip(np.percentile(steps, 5), 1e-4, 5e-3))


def _model(dt: float, meas_sd: float, jerk_psd: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    from filterpy.common import Q_discrete_white_noise  # lazy: filterpy (imports scipy: seconds), only when this runs

    F = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    Q = Q_discrete_white_noise(dim=3, dt=dt, var=jerk_psd * dt)  # var: jerk variance per step
    H = np.array([[1.0, 0.0, 0.0]])
    R = np.array([[meas_sd * meas_sd]])
    return F, Q, H, R


def smooth(traj: Trajectory, meas_sd: float | None = None, jerk_psd: float = JERK_PSD) -> Smoothed:
    """Return RTS-smoothed position, velocity and acceleration of ``traj``.

    Parameters
    ----------
    traj : Trajectory
        Samples; at a constant rate (within 1 %) the model uses the median
        interval, otherwise each interval.
    meas_sd : float, optional
        Position measurement noise (m); default from the pixel size.
    jerk_psd : float
        White-jerk intensity ((m/s^3)^2/Hz) of the motion model.
    """
    if traj.n < 2:
        raise InputError(f"{traj.id}: need at least 2 samples to smooth")
    dts = np.diff(traj.t)
    dt = float(np.median(dts))
    if meas_sd is None:
        px = pixel_size(traj)
        meas_sd = float(np.sqrt(px * px / 12.0 + (CLICK_SD_PX * px) ** 2))
    F, Q, H, R = _model(dt, meas_sd, jerk_psd)
    n = traj.n
    if np.allclose(dts, dt, rtol=0.01, atol=0.0):
        Fs, Qs = [F] * n, [Q] * n
    else:  # uneven sampling (a hand-made file): the model follows each interval
        steps = [_model(float(d), meas_sd, jerk_psd) for d in dts]
        Fs, Qs = [F] + [m[0] for m in steps], [Q] + [m[1] for m in steps]
    s = _smooth_pass(traj.x + 1j * traj.z, F, Q, Fs, Qs, H, R, meas_sd)  # real part x, imaginary z: see above
    t = np.array(traj.t)
    lateral: dict[str, np.ndarray] = {}
    if traj.y is not None:
        sy = _smooth_pass(traj.y + 0j, F, Q, Fs, Qs, H, R, meas_sd)
        lateral = {"y": sy[:, 0].real.copy(), "vy": sy[:, 1].real.copy(), "ay": sy[:, 2].real.copy()}
    return Smoothed(t=t, x=s[:, 0].real.copy(), z=s[:, 0].imag.copy(), vx=s[:, 1].real.copy(), vz=s[:, 1].imag.copy(),
                    ax=s[:, 2].real.copy(), az=s[:, 2].imag.copy(), meas_sd=meas_sd, **lateral)


def _smooth_pass(zs: np.ndarray, F: np.ndarray, Q: np.ndarray, Fs: list[np.ndarray], Qs: list[np.ndarray],
                 H: np.ndarray, R: np.ndarray, meas_sd: float) -> np.ndarray:
    """Return the (n, 3) complex smoothed (position, velocity, acceleration) of the complex samples ``zs``."""
    # lazy: filterpy (imports scipy: seconds), only when this runs
    from filterpy.kalman import KalmanFilter, rts_smoother

    n = zs.shape[0]
    kf = KalmanFilter(dim_x=3, dim_z=1)
    kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
    kf.x = np.array([[zs[0]], [0.0], [0.0]], dtype=complex)
    # start: position known to the measurement noise; speed and acceleration of a kick, not known
    kf.P = np.diag([meas_sd * meas_sd, 1.0, 100.0])
    means = np.empty((n, 3, 1), dtype=complex)
    covs = np.empty((n, 3, 3))
    kf.update(zs[0])
    means[0], covs[0] = kf.x, kf.P
    for k in range(1, n):
        kf.predict(F=Fs[k], Q=Qs[k])
        kf.update(zs[k])
        means[k] = kf.x
        covs[k] = kf.P
    # filterpy's rts_smoother uses Fs[k] for the step k -> k+1; ours are indexed by the step's end
    xs, _, _, _ = rts_smoother(means, covs, Fs[1:] + [F], Qs[1:] + [Q])
    return np.asarray(xs[:, :, 0])
