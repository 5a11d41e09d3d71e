"""Setpoints that anticipate: the feasible reference through the inverse of the vehicle's response.

A replay knows its whole future, so the setpoint of frame k may depend on
frames after k. Given the identified response model H (`hil.replay.delay`, per axis
an FIR from setpoint to position, which holds the vehicle's delay), the
commanded path u is the regularised least-squares inverse over the whole
path::

    u = argmin |H u - r|^2 + MU |D u|^2        (r: the feasible reference, D: first difference)

solved once per axis as a banded linear system. For a pure delay d this is
the reference advanced by d; for the emulated loops, whose response also has
a lightly damped mode near 1 Hz, it corrects amplitude and phase too. MU keeps
the command smooth (the inverse would otherwise amplify what the vehicle
cannot follow); chosen per axis with `python -m bench tracking` (bundled
and --fresh generated trials; see MU).

Controllers that take feedforward (mellinger, lee) get velocity and
acceleration derived from u (`hil.replay.delay.derivatives`), consistent with the
positions as during identification; pid (which ignores them, like the
firmware) gets positions only. A 3D reference's y (lateral) is inverted through
the x model: the Crazyflie's x and y loops are the same (one gain set, a
symmetric frame), so the chirp identifies x only. A learned correction (`hil.batch.learn`) is added to
u before the derivatives. Everything still passes the guard.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.crazyflie.params import crazyflie2
from hil.replay.delay import AXES, AXIS_INDEX, ResponseModel, derivatives, identify_emulator
from hil.scoring import dtw
from hil.scoring.metrics import mse, scored_axes
from safety.feasible import limits_for

if TYPE_CHECKING:
    from safety.feasible import FeasibleLimits
    from safety.profile import LabProfile

# weight of the smoothness penalty per controller and axis (dimensionless: taps sum to 1), chosen with
# `python -m bench tracking` (MSE ratio to position-only over S9-T2, S2-T4, S7-T2, S10-T1 for 0.03..30).
# pid follows positions only, through a 0.55 s slow loop: its inverse must ask for much more than the
# reference, so a light penalty (0.5; at 10, S2-T4 x reached 3.8x, at 0.3-1 14-19x); below 0.3 the guard
# cuts what the inverse asks on vigorous trials (S7-T2 at 0.1: 466 mm of shaping). mellinger's z follows
# closely (z best at 0.1-0.3: S2-T4 232x at 0.3, 14x at 10), its x kicks ask for more than the guard passes
# (S7-T2 x 0.9x at 0.3, 2.4x at 3). lee x as before (10; S7-T2 x 1.3x at 30, S2-T4 28x at 30, 35x at 10),
# lee z 1 (S10-T1 z 26x at 1, 16x at 3, 6x at 10; S7-T2 z 24x at 1, 5x at 10).
MU = {"pid": {"x": 0.5, "z": 0.5}, "mellinger": {"x": 3.0, "z": 0.3}, "lee": {"x": 10.0, "z": 1.0}}


@dataclass(frozen=True, eq=False)
class Commands:
    """The setpoints to send (lab frame, z up), before the guard."""

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray | None  # (N, 3) m/s, None for controllers that ignore feedforward
    acc: np.ndarray | None  # (N, 3) m/s^2, idem


def invert(taps: np.ndarray, r: np.ndarray, mu: float) -> np.ndarray:
    """Return u minimising |H u - r|^2 + mu |D u|^2 with u[0] = 0, H the lower-triangular Toeplitz matrix of ``taps``.

    ``r`` and u are deviations from the start: u[0] = 0 pins the first setpoint on the reference's first point, so
    the vehicle starts at rest where the ankle starts (an unpinned inverse moved it 5-40 mm to anticipate the first
    frames, with pid).
    """
    import scipy.linalg as sl  # lazy: scipy (~1.4 s to import), only when this runs
    import scipy.sparse as sp  # lazy: scipy (~1.4 s to import), only when this runs

    n = r.shape[0]
    if n < 2:
        return np.zeros(n)
    n_taps = min(taps.shape[0], n)
    h = sp.diags([np.full(n - i, taps[i]) for i in range(n_taps)], [-i for i in range(n_taps)], shape=(n, n),
                 format="csc")[:, 1:]
    d = sp.diags([np.ones(n - 1), -np.ones(n - 1)], [0, 1], shape=(n - 1, n), format="csc")[:, 1:]
    a = (h.T @ h + mu * (d.T @ d)).tocsr()
    band = max(2, n_taps)  # H'H spans n_taps diagonals, D'D two
    # upper banded storage for solveh_banded: ab[band - 1 - j, i] = a[i - j, i]
    ab = np.zeros((band, n - 1))
    for off in range(min(band, n - 1)):
        ab[band - 1 - off, off:] = a.diagonal(off)
    u = np.zeros(n)
    u[1:] = sl.solveh_banded(ab, h.T @ r)
    return u


def smoothing(controller: str, axis: str) -> float:
    """Return the smoothness weight MU of ``controller`` on ``axis`` (the default's for an unknown controller)."""
    return MU.get(str(controller), MU["mellinger"])[axis]


def command(t: np.ndarray, reference: np.ndarray, model: ResponseModel, correction: np.ndarray | None = None,
            mu: float | None = None) -> Commands:
    """Return the setpoints that make the modelled vehicle fly ``reference`` (N, 3) at ``t``, plus ``correction``."""
    t = np.asarray(t, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    dt = float(np.median(np.diff(t)))
    m = model.resample(dt)
    pos = ref.copy()
    for a in AXES:
        k = AXIS_INDEX[a]
        w = smoothing(model.controller, a) if mu is None else mu
        pos[:, k] = ref[0, k] + invert(m.taps[a], ref[:, k] - ref[0, k], w)
    if np.ptp(ref[:, 1]) > 0.0:  # a 3D reference: y flies through x's loop (see the module docstring)
        w = smoothing(model.controller, "x") if mu is None else mu
        pos[:, 1] = ref[0, 1] + invert(m.taps["x"], ref[:, 1] - ref[0, 1], w)
    if correction is not None:
        pos = pos + np.asarray(correction, dtype=np.float64)
    if not model.feedforward:
        return Commands(t, pos, None, None)
    vel, acc = derivatives(t, pos)
    return Commands(t, pos, vel, acc)


# -- what the plan needs -------------------------------------------------------------------------


def feasible_limits(profile: LabProfile) -> FeasibleLimits:
    """Return the `safety.feasible.FeasibleLimits` of the profile's limits and its (overridden) Crazyflie."""
    cf = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    return limits_for(profile, cf.mass, cf.max_thrust, cf.max_tilt_deg, 4.0 * cf.thrust_min, cf.g)


_MODELS: dict[tuple, ResponseModel] = {}


def emulator_model(profile: LabProfile, controller: str, fps: float) -> ResponseModel:
    """Return the emulator's response model for ``controller`` at ``fps`` (identified once per process)."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.estimate import EstimateModel

    # the profile's vehicle and estimate, as hil.batch.simulate.vehicle_params/estimate_model build them
    params = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    key = (params, tuple(sorted(profile.estimate.items())), str(controller), round(float(fps), 6))
    if key not in _MODELS:
        estimate = EstimateModel.from_mapping(profile.estimate, where=f"{profile.source}: [estimate]")
        _MODELS[key] = identify_emulator(params, str(controller), fps, estimate=estimate)
    return _MODELS[key]


def feasible_scores(t: np.ndarray, asked: np.ndarray, ref: np.ndarray, meas: np.ndarray) -> dict[str, Any]:
    """Return metrics.json ``feasible``: the asked-for path's max deviation from ``ref``, MSE/DTW of ``meas`` against
    it."""
    out: dict[str, Any] = {"max_deviation_m": float(np.max(np.linalg.norm(asked - ref, axis=1)))}
    axes = scored_axes(ref)
    out["mse"] = {a: mse(asked[:, "xyz".index(a)], meas[:, "xyz".index(a)]) for a in axes}
    out["dtw"] = {a: float(dtw.dtw_distance(asked[:, "xyz".index(a)], meas[:, "xyz".index(a)])) for a in axes}
    return out

