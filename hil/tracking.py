"""Setpoints that anticipate: the feasible reference through the inverse of the vehicle's response.

A replay knows its whole future, so the setpoint of frame k may depend on
frames after k. Given the identified response model H (`hil.delay`, per axis
an FIR from setpoint to position, which holds the vehicle's delay), the
commanded path u is the regularised least-squares inverse over the whole
path::

    u = argmin |H u - r|^2 + MU |D u|^2        (r: the feasible reference, D: first difference)

solved once per axis as a banded linear system. For a pure delay d this is
the reference advanced by d; for the emulated loops, whose response also has
a lightly damped mode near 1 Hz, it corrects amplitude and phase too. MU keeps
the command smooth (the inverse would otherwise amplify what the vehicle
cannot follow); chosen with `python -m bench feedforward` on generated
trajectories outside the bundled set.

Controllers that take feedforward (mellinger, lee) get velocity and
acceleration derived from u (`hil.delay.derivatives`), consistent with the
positions as during identification; pid (which ignores them, like the
firmware) gets positions only. A learned correction (`hil.learn`) is added to
u before the derivatives. Everything still passes the guard.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.delay import AXES, AXIS_INDEX, ResponseModel, derivatives

MU = 10.0  # weight of the smoothness penalty (dimensionless: taps sum to ~1); see the module docstring


@dataclass(frozen=True, eq=False)
class Commands:
    """The setpoints to send (lab frame, z up), before the guard."""

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray | None  # (N, 3) m/s, None for controllers that ignore feedforward
    acc: np.ndarray | None  # (N, 3) m/s^2, idem


def invert(taps: np.ndarray, r: np.ndarray, mu: float = MU) -> np.ndarray:
    """Return u minimising |H u - r|^2 + mu |D u|^2, H the lower-triangular Toeplitz matrix of ``taps``."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spl

    n = r.shape[0]
    n_taps = min(taps.shape[0], n)
    h = sp.diags([np.full(n - i, taps[i]) for i in range(n_taps)], [-i for i in range(n_taps)], shape=(n, n), format="csc")
    d = sp.diags([np.ones(n - 1), -np.ones(n - 1)], [0, 1], shape=(n - 1, n), format="csc")
    a = (h.T @ h + mu * (d.T @ d)).tocsc()
    return np.asarray(spl.spsolve(a, h.T @ r), dtype=np.float64)


def command(t: np.ndarray, reference: np.ndarray, model: ResponseModel, correction: np.ndarray | None = None,
            mu: float = MU) -> Commands:
    """Return the setpoints that make the modelled vehicle fly ``reference`` (N, 3) at ``t``, plus ``correction``."""
    t = np.asarray(t, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    dt = float(np.median(np.diff(t)))
    m = model.resample(dt)
    pos = ref.copy()
    for a in AXES:
        k = AXIS_INDEX[a]
        pos[:, k] = ref[0, k] + invert(m.taps[a], ref[:, k] - ref[0, k], mu)
    if correction is not None:
        pos = pos + np.asarray(correction, dtype=np.float64)
    if not model.feedforward:
        return Commands(t, pos, None, None)
    vel, acc = derivatives(t, pos)
    return Commands(t, pos, vel, acc)
