"""3D trajectories: the feasible reference's solve time in 3D beside the planar one, and y tracked beside x.

Each bundled trial gets a 3D twin whose lateral y is half its x played backwards (as lively as
the kick, uncorrelated with it). Table 1: the feasible reference of the trial (planar polygon
programme, the baseline) and of its twin (second-order cones on x, y, z), solve time and the
largest deviation. Table 2: each trial simulated in-process (position mode, each controller;
mellinger with feedforward, whose y goes through the x response model)
as it is (the baseline: MSE x) and turned a quarter (its x flown as y, x held): the vehicle's
x and y loops are the same, so the turned trial's MSE y should be the trial's MSE x.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from dataclasses import replace

from bench import target
from hil.replay.tracking import feasible_limits
from safety.feasible import feasible_reference
from safety.placement import place
from safety.profile import DEFAULT_PROFILE
from trajectories import load_trajectory
from trajectories.trajectory import Trajectory

TRIALS = ("S2-T4", "S3-T3", "S7-T2", "S8-T1")
Y_OF_X = 0.5  # the twin's y: this times x, played backwards


def twin(traj: Trajectory) -> Trajectory:
    """Return ``traj`` with a lateral y: ``Y_OF_X`` times its x reversed, starting at 0 (m)."""
    y = Y_OF_X * traj.x[::-1]
    return replace(traj, id=f"{traj.id}-3d", y=y - y[0])


def turned(traj: Trajectory) -> Trajectory:
    """Return ``traj`` turned a quarter about z: its x as the lateral y, x held at 0 (m)."""
    return replace(traj, id=f"{traj.id}-turned", x=0.0 * traj.x, y=traj.x)


def _solve(traj: Trajectory) -> tuple[float, float]:
    placed = place(traj, DEFAULT_PROFILE)
    start = time.perf_counter()
    fp = feasible_reference(placed.t, placed.pos, DEFAULT_PROFILE, feasible_limits(DEFAULT_PROFILE))
    return time.perf_counter() - start, fp.max_deviation_m


def main(argv: list[str]) -> None:
    """Print the solve-time table and the tracking table."""
    from hil.batch import simulate

    _solve(load_trajectory("S3-T3"))  # imports (scipy, clarabel) out of the timings
    print(f"{'trial':<8} {'n':>5} {'planar s':>9} {'3D s':>7} {'planar dev mm':>14} {'3D dev mm':>10}")
    ratios = []
    for tid in TRIALS:
        traj = load_trajectory(tid)
        flat = [_solve(traj) for _ in range(3)]
        deep = [_solve(twin(traj)) for _ in range(3)]
        tf, td = statistics.median(f[0] for f in flat), statistics.median(d[0] for d in deep)
        ratios.append(td / tf)
        print(f"{tid:<8} {traj.n:>5} {tf:>9.3f} {td:>7.3f} {flat[0][1] * 1e3:>14.2f} {deep[0][1] * 1e3:>10.2f}")
    target("feasible reference, 3D / planar solve time (median over trials)", statistics.median(ratios), 2.0,
           higher_is_better=False)
    print(f"\n{'trial':<8} {'controller':<13} {'MSE x':>8} {'turned: MSE y':>14} {'ratio':>6}  "
          "(1e-3 m^2, in-process)")
    worst = 0.0
    for tid in TRIALS[:3]:
        for controller, ff in (("pid", False), ("mellinger", False), ("lee", False), ("mellinger", True)):
            mse = []
            for traj in (load_trajectory(tid), turned(load_trajectory(tid))):
                spec = replace(simulate.prepare(tid, controller, ff, None), trajectory=traj)
                with tempfile.TemporaryDirectory() as out:
                    mse.append(simulate.run(spec, out, plots=False).metrics.mse)
            rel = mse[1]["y"] / mse[0]["x"]
            worst = max(worst, rel, 1.0 / rel)
            name = controller + (" ff" if ff else "")
            print(f"{tid:<8} {name:<13} {mse[0]['x'] * 1e3:>8.3f} {mse[1]['y'] * 1e3:>14.3f} {rel:>6.3f}")
    target("y tracked as x: worst MSE y (turned) / MSE x (as is), or its inverse", worst, 1.1, higher_is_better=False)
    print(f"median 3D / planar solve time {statistics.median(ratios):.2f}; worst y/x tracking ratio {worst:.2f}")
