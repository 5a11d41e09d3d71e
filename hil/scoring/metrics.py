"""Tracking scores of a flight, as in the paper: MSE per axis, DTW minimum-path distance, lag.

The paper (reference/paper.tex, Sec. IV) scores each axis of the response
against the infant's ankle path with the mean squared error (one-to-one
correspondence) and the Dynamic Time Warping minimum-path distance (synchrony,
``hil.scoring.dtw``). We add a cross-correlation lag per axis because the paper's
qualitative finding -- phase lag on periodic kicks -- deserves a number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.scoring import dtw

AXES = ("x", "z")  # the paper's sagittal-plane axes; y is constant by placement of a planar trajectory
AXES_3D = ("x", "y", "z")  # a 3D trajectory's (CSV v2): its lateral y is scored too


def scored_axes(ref: np.ndarray) -> tuple[str, ...]:
    """Return the axes a run is scored on: x, y, z when the reference ``ref`` (n, 3) moves in y, else x, z.

    A planar trajectory is placed at a constant lab y, so its scores (and metrics.json) keep the
    paper's two axes; a 3D one's y is scored like x and z. Decided from the reference alone, so
    ``hil report`` draws a run directory's plots from its flight.csv the same way.
    """
    r = np.asarray(ref, dtype=np.float64).reshape(-1, 3)
    return AXES_3D if r.shape[0] and np.ptp(r[:, 1]) > 0.0 else AXES


@dataclass(frozen=True, eq=False)
class Flight:
    """The scored series of one run: reference and measured position at each setpoint instant."""

    t: np.ndarray  # (n,) s from the first setpoint
    ref: np.ndarray  # (n, 3) m, lab frame z up: the placed trajectory (before the guard)
    meas: np.ndarray  # (n, 3) m, lab frame z up: measured position at t[k]

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=np.float64).reshape(-1)
        ref = np.asarray(self.ref, dtype=np.float64).reshape(-1, 3)
        meas = np.asarray(self.meas, dtype=np.float64).reshape(-1, 3)
        if not (t.shape[0] == ref.shape[0] == meas.shape[0]):
            raise ValueError("t, ref and meas must have the same number of rows")
        for name, arr in (("t", t), ("ref", ref), ("meas", meas)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    def axis(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Return (reference, measured) series of axis ``name`` ("x", "y" or "z")."""
        k = "xyz".index(name)
        return self.ref[:, k], self.meas[:, k]


@dataclass(frozen=True)
class AxisScores:
    """Scores of one axis."""

    mse: float  # m^2, mean of (ref - meas)^2
    dtw: float  # m, minimum-path sum of |ref_i - meas_j| (paper's DTW)
    lag_s: float  # s, cross-correlation lag, positive = response late


@dataclass(frozen=True)
class Scores:
    """Scores of a flight on the paper's two axes, and y for a 3D trajectory."""

    x: AxisScores
    z: AxisScores
    samples: int  # rows scored
    duration_s: float  # s, last minus first setpoint time
    y: AxisScores | None = None  # lateral, when the reference moves in y (`scored_axes`); None: planar

    @property
    def axes(self) -> tuple[str, ...]:
        """Return the scored axes: ("x", "z"), or ("x", "y", "z") for a 3D run."""
        return AXES if self.y is None else AXES_3D

    def axis(self, name: str) -> AxisScores:
        """Return the scores of axis ``name`` ("x", "z", or "y" of a 3D run)."""
        found = {"x": self.x, "y": self.y, "z": self.z}[name]
        if found is None:
            raise KeyError(f"axis {name!r} is not scored on a planar run")
        return found


def mse(ref: np.ndarray, meas: np.ndarray) -> float:
    """Return the mean squared error between two equal-length series (m^2 for metres)."""
    a = np.asarray(ref, dtype=np.float64)
    b = np.asarray(meas, dtype=np.float64)
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f"mse needs two non-empty series of equal shape, got {a.shape} and {b.shape}")
    return float(np.mean((a - b) ** 2))


def lag(t: np.ndarray, ref: np.ndarray, meas: np.ndarray, max_lag_s: float = 1.0) -> float:
    """Return the delay of ``meas`` behind ``ref`` in seconds (positive = response late).

    The lag is the peak of the correlation coefficient between ``ref`` and
    ``meas`` shifted by k samples, each computed over the overlap of the two
    (so the finite window does not bias the peak towards k = 0), for
    |k| <= ``max_lag_s`` (bounded so a periodic kick does not lock onto the
    next cycle), refined below one sample by a parabola through the peak and
    its neighbours. The series are taken as uniformly sampled at the mean
    step of ``t`` (setpoints go out at the video's frame rate). A constant
    series has no defined lag: 0.0 is returned.
    """
    t = np.asarray(t, dtype=np.float64)
    a = np.asarray(ref, dtype=np.float64)
    b = np.asarray(meas, dtype=np.float64)
    n = a.shape[0]
    if n < 3 or np.ptp(a) == 0.0 or np.ptp(b) == 0.0:
        return 0.0
    dt = (t[-1] - t[0]) / (n - 1)
    max_k = int(min(n // 2, max(1, round(max_lag_s / dt))))
    ks = np.arange(-max_k, max_k + 1)
    c = np.empty(ks.shape[0])
    for idx, k in enumerate(ks):
        # r(k) = corr(a[i], b[i + k]) over the overlapping samples.
        x, y = (a[: n - k], b[k:]) if k >= 0 else (a[-k:], b[: n + k])
        x = x - x.mean()
        y = y - y.mean()
        den = np.sqrt(np.dot(x, x) * np.dot(y, y))
        c[idx] = np.dot(x, y) / den if den > 0.0 else -np.inf
    i = int(np.argmax(c))
    frac = 0.0
    if 0 < i < c.shape[0] - 1 and np.isfinite(c[i - 1]) and np.isfinite(c[i + 1]):
        denom = c[i - 1] - 2.0 * c[i] + c[i + 1]
        if denom < 0.0:
            frac = 0.5 * (c[i - 1] - c[i + 1]) / denom
    return float((ks[i] + frac) * dt)


def score(flight: Flight) -> Scores:
    """Return MSE, DTW and lag of ``flight`` on the x and z axes, and y of a 3D run (needs >= 2 samples)."""
    if flight.n < 2:
        raise ValueError(f"scoring needs at least 2 samples, got {flight.n}")
    per_axis = {}
    for name in scored_axes(flight.ref):
        ref, meas = flight.axis(name)
        per_axis[name] = AxisScores(
            mse=mse(ref, meas),
            dtw=dtw.dtw_distance(ref, meas),
            lag_s=lag(flight.t, ref, meas),
        )
    return Scores(
        x=per_axis["x"],
        z=per_axis["z"],
        samples=flight.n,
        duration_s=float(flight.t[-1] - flight.t[0]),
        y=per_axis.get("y"),
    )
