"""Physical bounds on a trajectory's samples: what a recorded infant kick can possibly be.

A sample outside these is not a kick but a unit mistake, a corrupt file or an
attack, and is refused where it enters (`trajectories.csvio`), so nothing
non-physical ever reaches placement, smoothing or the safety guard (unchecked, a 5e-324 s
step becomes NaN setpoints, a 1e200 m position an OverflowError).
"""

from __future__ import annotations

import numpy as np

# s: the shortest sample interval, 10 kHz. High-speed cameras film kicks at <= 1000 fps;
# a setpoint stream faster than the vehicle's own 1 kHz loop cannot be flown anyway.
MIN_DT_S = 1e-4
# s: the longest sample interval. 0.1 fps is no video of a kick; the smoother's motion model
# (trajectories.smoothing) turns singular beyond about a minute between samples.
MAX_DT_S = 10.0
_DT_TOL = 1e-9  # relative: 10 kHz samples computed as k / 1e4 may round a hair below MIN_DT_S
MAX_ABS_T_S = 1e6  # s, |t|: 11 days; a recording's clock, not a video's length
# m, |x|, |y| and |z|: an infant's ankle moves well within a metre; 1 km leaves room for any
# calibration offset while refusing pixel counts taken for metres by a factor 1e3.
MAX_ABS_POS_M = 1e3


def first_violation(t: np.ndarray, x: np.ndarray, z: np.ndarray,
                    y: np.ndarray | None = None) -> tuple[int, str] | None:
    """Return (row index, reason) of the first sample outside the bounds, or None.

    ``t``, ``x``, ``z`` (and ``y`` of a 3D trajectory) are finite float64 arrays of equal length,
    ``t`` strictly increasing.
    """
    bad = (np.abs(t) > MAX_ABS_T_S) | (np.abs(x) > MAX_ABS_POS_M) | (np.abs(z) > MAX_ABS_POS_M)
    if y is not None:
        bad |= np.abs(y) > MAX_ABS_POS_M
    close = np.zeros(t.shape[0], dtype=bool)
    steps = np.diff(t)
    close[1:] = (steps < MIN_DT_S * (1.0 - _DT_TOL)) | (steps > MAX_DT_S)
    hits = np.flatnonzero(bad | close)
    if hits.size == 0:
        return None
    k = int(hits[0])
    reason = sample_reason(float(t[k]), float(x[k]), float(z[k]), float(t[k - 1]) if k else None,
                           None if y is None else float(y[k]))
    assert reason is not None  # the same bounds as ``bad`` and ``close``: a hit has a reason
    return k, reason


def sample_reason(t: float, x: float, z: float, t_prev: float | None, y: float | None = None) -> str | None:
    """Return why one sample is outside the bounds (naming the column), or None when it is inside."""
    if abs(t) > MAX_ABS_T_S:
        return f"column t: {t:g} s is beyond the +-{MAX_ABS_T_S:g} s a recording's clock may reach"
    for name, v in (("x", x), ("y", 0.0 if y is None else y), ("z", z)):
        if abs(v) > MAX_ABS_POS_M:
            return f"column {name}: {v:g} m is beyond the +-{MAX_ABS_POS_M:g} m an ankle can move (unit mistake?)"
    if t_prev is not None and t - t_prev < MIN_DT_S * (1.0 - _DT_TOL):
        return (f"column t: {t - t_prev:.3g} s after the previous sample; samples must be at least "
                f"{MIN_DT_S:g} s apart ({1 / MIN_DT_S:g} Hz at most)")
    if t_prev is not None and t - t_prev > MAX_DT_S:
        return f"column t: {t - t_prev:.3g} s after the previous sample; samples must be at most {MAX_DT_S:g} s apart"
    return None
