"""The vehicle's response, identified: a per-axis FIR model from setpoint to position, and its delay.

Why a model and not only a delay: the emulated Crazyflie's closed loop is not
a pure delay. Measured with a 1 Hz, 3 cm sine on x with exact velocity and
acceleration feedforward, on the in-process emulator: shifting the
feedforward by any single delay leaves mellinger at 9-13 mm rms and lee at
12-18 mm, because the position loop with the attitude loop's 0.14 s lag has a
lightly damped mode near 1 Hz (acceleration feedforward alone moves lee 3.2x
as far as asked at 1 Hz). A linear FIR model per axis captures delay and that
resonance; `hil.replay.tracking` inverts it over the whole known path. The delay
reported (metrics.json ``feedforward.delay_s``) is the model's
cross-correlation lag on the identification signal, the figure comparable
with the paper's phase lag.

Why the DC gain is pinned: a least-squares FIR fitted to a chirp alone
takes its DC gain (the sum of the taps: where a held offset ends) from the
few low-frequency seconds of the chirp and from an impulse response cut at
the window. With 1.5 s that gave pid z 1.185 (its step overshoots 15 %
and returns over ~4 s, past the window) and lee z 0.85 (lee's z response
under acceleration feedforward sags in motion): a held 60 mm offset
commanded through the inverse ended 9 mm short with pid and 10-17 mm beyond
with lee. The emulated vehicle ends on a held setpoint with every
controller (pid and mellinger integrate the position error; lee, without a
position integrator, has the vehicle's mass: a 60 mm step ends at
59.9 mm), so the emulator's model is fitted with its DC gain pinned to
``EMULATOR_DC_GAIN`` = 1 (equality-constrained least squares), over a window
of MODEL_S (4 s for pid), on a signal that ends with a held offset (``HOLD_M`` for ``HOLD_S``,
then back) so the slow tail is fitted too. A plateau measurement is no
substitute: lee z with feedforward reads 0.79 on it, a slow nonlinear deficit
that a held command does not show. A recorded run (`identify_series`) keeps
the unconstrained fit: a real vehicle's DC gain is what it measured.

Two sources:

- `identify_emulator`: a 30 s accel-limited chirp (0.05 -> 3 Hz, <= 3 cm) on
  each axis of the in-process emulator (firmware_model.crazyflie.simulator),
  then the held offset, with the feedforward the controller would get
  (velocity and acceleration derived from the setpoints, for controllers that
  use them);
- `identify_series`: a recorded run of any vehicle (flight.csv: reference ->
  measured position, read by `hil.batch.learn.identify_run`), for a real vehicle
  whose response differs.

The model acts on deviations from the start point, on the frame grid of the
identification (``dt``); `resample` brings it to another frame rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from hil.scoring.metrics import lag

if TYPE_CHECKING:
    from firmware_model.crazyflie.estimate import EstimateModel
    from firmware_model.crazyflie.params import CrazyflieParams

AXES = ("x", "z")
AXIS_INDEX = {"x": 0, "z": 2}
# s of impulse response kept, per controller: pid's step overshoots 15 % and settles within ~4 s; mellinger and
# lee settle within ~1.2 s, and a longer window only adds taps the chirp pins down poorly (S2-T1 mellinger x
# feedforward 15.6x with 1.5 s, 6.2x with 4 s; pid S2-T4 x 12x with 1.5 s, 19x with 4 s)
MODEL_S = {"pid": 4.0, "mellinger": 1.5, "lee": 1.5}
MODEL_S_OTHER = 4.0  # s, for a vehicle of unknown controller (a recorded run): the slowest loop's
CHIRP_S = 30.0  # s per axis
CHIRP_F0, CHIRP_F1 = 0.05, 3.0  # Hz: below, a kick is slower than the loop; above, no infant kicks
CHIRP_AMP_M = 0.03  # m, peak excursion at low frequency
CHIRP_ACC = 2.5  # m/s^2, peak acceleration: the amplitude falls as 1/f^2 above ~1.5 Hz
RAMP_S = 1.0  # s of fade in and out
EMULATOR_DC_GAIN = 1.0  # where a held offset ends, per unit, on the emulator (see above)
HOLD_M = 0.05  # m, the held offset after the chirp (a large kick)
HOLD_S = 16.0  # s per plateau (offset, then back): four times the longest window, so the fit sees the tail settle


@dataclass(frozen=True, eq=False)
class ResponseModel:
    """Setpoint -> position response per axis: y[k] = sum_i taps[i] u[k - i] (deviations from the start)."""

    controller: str
    feedforward: bool  # True: the setpoints carried velocity/acceleration derived from the positions
    dt: float  # s, frame spacing of the taps
    taps: Mapping[str, np.ndarray]  # axis -> (L,) dimensionless
    delay_s: Mapping[str, float]  # axis -> s, cross-correlation lag of the response
    source: str  # "emulator chirp" or a run directory
    extra: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Return the JSON-ready summary for metrics.json (no taps)."""
        return {"delay_s": {a: round(float(self.delay_s[a]), 4) for a in AXES}, "source": self.source,
                "model_taps": len(self.taps["x"]), "model_dt_s": self.dt}

    def resample(self, dt: float) -> "ResponseModel":
        """Return the model on frame spacing ``dt`` (s): the step response interpolated, then differenced."""
        if abs(dt - self.dt) < 1e-9 * self.dt:
            return self
        taps = {}
        for a in AXES:
            step = np.cumsum(self.taps[a])
            t_old = (np.arange(step.size) + 1) * self.dt
            n = int(round(self.taps[a].shape[0] * self.dt / dt))
            t_new = (np.arange(n) + 1) * dt
            s_new = np.interp(t_new, np.concatenate(([0.0], t_old)), np.concatenate(([0.0], step)))
            taps[a] = np.diff(np.concatenate(([0.0], s_new)))
        return ResponseModel(self.controller, self.feedforward, dt, taps, self.delay_s, self.source, self.extra)


def model_s(controller: str) -> float:
    """Return the length (s) of the impulse response kept for ``controller`` (MODEL_S_OTHER when unknown)."""
    return MODEL_S.get(str(controller), MODEL_S_OTHER)


def chirp(fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (t, u): the identification signal at ``fps`` frames/s (s, m), at rest at both ends.

    The chirp, then ``HOLD_M`` held for ``HOLD_S`` and the start held for ``HOLD_S``, each reached by a
    ``RAMP_S`` raised-cosine step (smooth, so the derived feedforward stays bounded).
    """
    t = np.arange(0.0, CHIRP_S, 1.0 / fps)
    f = CHIRP_F0 * (CHIRP_F1 / CHIRP_F0) ** (t / CHIRP_S)
    phase = 2.0 * math.pi * np.cumsum(f) / fps
    amp = np.minimum(CHIRP_AMP_M, CHIRP_ACC / (2.0 * math.pi * f) ** 2)
    fade = np.minimum(1.0, t / RAMP_S) * np.minimum(1.0, (CHIRP_S - t) / RAMP_S)
    th = np.arange(0.0, 2.0 * HOLD_S, 1.0 / fps)
    up = HOLD_M * 0.5 * (1.0 - np.cos(math.pi * np.clip(th / RAMP_S, 0.0, 1.0)))
    down = HOLD_M * 0.5 * (1.0 + np.cos(math.pi * np.clip((th - HOLD_S) / RAMP_S, 0.0, 1.0)))
    hold = np.where(th < HOLD_S, up, down)
    return np.concatenate((t, CHIRP_S + th)), np.concatenate((amp * np.sin(phase) * fade, hold))


def derivatives(t: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (velocity, acceleration) of samples ``u`` (N, ...) at ``t``: central differences, 0 at the ends."""
    u = np.asarray(u, dtype=np.float64)
    vel = np.zeros_like(u)
    acc = np.zeros_like(u)
    if u.shape[0] < 3:
        return vel, acc
    hs = np.diff(t).reshape((-1,) + (1,) * (u.ndim - 1))
    v_mid = np.diff(u, axis=0) / hs
    vel[1:-1] = 0.5 * (v_mid[1:] + v_mid[:-1])
    acc[1:-1] = np.diff(v_mid, axis=0) / (0.5 * (hs[1:] + hs[:-1]))
    return vel, acc


def fit_fir(u: np.ndarray, y: np.ndarray, n_taps: int, dc: float | None = None) -> np.ndarray:
    """Return the (n_taps,) least-squares FIR taps h with y[k] ~ sum_i h[i] u[k - i], sum(h) = ``dc`` if given."""
    n = u.shape[0]
    m = np.zeros((n, n_taps))
    for i in range(n_taps):
        m[i:, i] = u[: n - i]
    if dc is None:
        return np.linalg.lstsq(m, y, rcond=None)[0]
    # equality-constrained least squares by its KKT system: [M'M 1; 1' 0] [h; l] = [M'y; dc]
    kkt = np.zeros((n_taps + 1, n_taps + 1))
    kkt[:n_taps, :n_taps] = m.T @ m
    kkt[:n_taps, n_taps] = kkt[n_taps, :n_taps] = 1.0
    rhs = np.concatenate((m.T @ y, [dc]))
    return np.linalg.solve(kkt, rhs)[:n_taps]


def identify_emulator(params: CrazyflieParams, controller: str, fps: float, seed: int = 0,
                      estimate: EstimateModel | None = None) -> ResponseModel:
    """Return the response model of the in-process emulator flying ``controller`` at ``fps`` setpoints/s."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.controllers import get_controller

    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import simulate_track

    ff = get_controller(controller).uses_feedforward
    t, u = chirp(fps)
    n_taps = int(round(model_s(controller) * fps))
    taps, delay = {}, {}
    for a in AXES:
        k = AXIS_INDEX[a]
        pos = np.zeros((t.size, 3))
        pos[:, 2] = 1.0
        pos[:, k] += u
        vel = acc = None
        if ff:
            vel, acc = np.zeros_like(pos), np.zeros_like(pos)
            vel[:, k], acc[:, k] = derivatives(t, u)
        y = simulate_track(params, controller, t, pos, vel=vel, acc=acc, estimate=estimate,
                           seed=seed).pos[:, k] - pos[0, k]
        taps[a] = fit_fir(u, y, n_taps, dc=EMULATOR_DC_GAIN)
        chirp_part = t < CHIRP_S
        delay[a] = lag(t[chirp_part], u[chirp_part], y[chirp_part])
    return ResponseModel(controller, ff, 1.0 / fps, taps, delay,
                         f"emulator chirp ({CHIRP_F0:g}-{CHIRP_F1:g} Hz) and a held {HOLD_M * 1e3:g} mm")


def identify_series(t: np.ndarray, ref: np.ndarray, meas: np.ndarray, controller: str, feedforward: bool,
                    source: str) -> ResponseModel:
    """Return the response model of recorded series: ``ref`` and ``meas`` (N, 3) m at ``t`` (N,) s.

    Best from a position-mode run (its setpoints are the reference, shaped only by the guard).
    """
    dt = float(np.median(np.diff(t)))
    n_taps = int(round(model_s(controller) / dt))
    taps, delay = {}, {}
    for a in AXES:
        k = AXIS_INDEX[a]
        taps[a] = fit_fir(ref[:, k] - ref[0, k], meas[:, k] - ref[0, k], n_taps)
        delay[a] = lag(t, ref[:, k], meas[:, k])
    return ResponseModel(controller, feedforward, dt, taps, delay, source)
