"""Trajectories: smoothing time over the 13 bundled trials, and speed error against frame differencing.

Baseline for time: the textbook filterpy use, one real 3-state filter +
RTS smoother per axis (``batch_filter`` + ``rts_smoother`` twice). Ours: one
complex-state pass for both axes (``trajectories.smoothing``). Baseline for
accuracy: central frame differences of the digitized samples.
"""

from __future__ import annotations

import time

import numpy as np


def _per_axis_baseline(traj) -> None:
    from filterpy.kalman import KalmanFilter, rts_smoother

    from trajectories.smoothing import JERK_PSD, _model, pixel_size

    px = pixel_size(traj)
    F, Q, H, R = _model(float(np.median(np.diff(traj.t))), float(np.sqrt(px * px / 12 + (0.5 * px) ** 2)), JERK_PSD)
    for series in (traj.x, traj.z):
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.F, kf.Q, kf.H, kf.R = F, Q, H, R
        kf.x = np.array([[series[0]], [0.0], [0.0]])
        means, covs, _, _ = kf.batch_filter(series)
        rts_smoother(means, covs, [F] * traj.n, [Q] * traj.n)


def main(argv: list[str]) -> None:
    """Print smoothing timings (ours vs per-axis baseline) and speed errors (ours vs frame differencing)."""
    from trajectories import Trajectory, dataset, load_trajectory
    from trajectories.smoothing import smooth

    trajs = [load_trajectory(tid) for tid in dataset.bundled_ids()]
    smooth(trajs[0])  # imports and first-call costs out of the timing
    samples = sum(t.n for t in trajs)
    rows = []
    for name, fn in (("complex joint (ours)", smooth), ("per-axis baseline", _per_axis_baseline)):
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            for tr in trajs:
                fn(tr)
            best = min(best, time.perf_counter() - t0)
        rows.append((name, best))
    print(f"smoothing all 13 bundled trials ({samples} samples), best of 3:")
    print(f"  {'method':24s} {'wall s':>8s} {'us/sample':>10s} {'ratio':>7s}")
    for name, wall in rows:
        print(f"  {name:24s} {wall:8.3f} {wall / samples * 1e6:10.1f} {wall / rows[0][1]:7.2f}")
    s8 = next(t for t in trajs if t.id == "S8-T1")
    t0 = time.perf_counter()
    smooth(s8)
    print(f"  S8-T1 alone ({s8.n} samples): {time.perf_counter() - t0:.3f} s")

    fps, px = 30.0, 0.0012
    rng = np.random.default_rng(7)
    t = np.arange(0, 10, 1 / fps)
    w = 2 * np.pi * 1.5
    x_true, v_true = 0.06 * np.sin(w * t), 0.06 * w * np.cos(w * t)
    print("\nspeed error on 1.5 Hz, 6 cm sine kicks digitized at 1.2 mm/px + 0.4 px clicking error (m/s):")
    print(f"  {'method':24s} {'max':>7s} {'rms':>7s} {'held max':>9s}")
    errs = {}
    for _seed in range(5):
        qx = np.rint(x_true / px + 0.4 * rng.standard_normal(t.size)) * px
        held = np.rint(0.03 / px + 0.4 * rng.standard_normal(t.size)) * px
        for name, v, vh in (
            ("Kalman + RTS (ours)", smooth(Trajectory(t, qx, 0 * t, fps, "b", "bench", {"m_per_px": str(px)})).vx,
             smooth(Trajectory(t, held, 0 * t, fps, "b", "bench", {"m_per_px": str(px)})).vx),
            ("frame differences", np.gradient(qx, t), np.gradient(held, t)),
        ):
            e = np.abs(v - v_true)[15:-15]
            acc = errs.setdefault(name, [0.0, [], 0.0])
            acc[0] = max(acc[0], e.max())
            acc[1].append(np.sqrt(np.mean(e**2)))
            acc[2] = max(acc[2], np.abs(vh)[15:-15].max())
    for name, (mx, rms, hm) in errs.items():
        print(f"  {name:24s} {mx:7.3f} {np.mean(rms):7.3f} {hm:9.3f}")
