"""Position-only vs feedforward vs learned, on the bundled trials and on trials the tuning never saw.

    python -m bench tracking                 # the 13 bundled trials, all controllers, 10 learning iterations
    python -m bench tracking --fresh         # 6 generated trials (trajectories.dataset with other seeds)
    python -m bench tracking --quick         # 4 bundled trials, 3 learning iterations
    python -m bench tracking --check         # exit 1 when a target below is missed (it is: see README)

Per trial: the best controller of each mode (lowest MSE x + z against the
ankle path), its MSE x/z (1e-3 m^2), DTW x/z (m) and lag x/z (s), the ratio
position/feedforward and position/learned, and `hil check`'s shaping verdict
before (the causal guard's shift) and after (the feasible reference's
deviation) against max_deviation. Targets: feedforward >= 10x on
every trial whose feasible reference is within max_deviation, both axes, and
never worse; learned >= 30x; residual lag < 0.05 s; no breach, no floor contact.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hil.scoring import dtw
from hil.scoring.metrics import lag
from trajectories import dataset

CONTROLLERS = ("pid", "mellinger", "lee")
FRESH = (("S1-T1", 7), ("S5-T2", 11), ("S7-T2", 13), ("S2-T4", 17), ("S6-T1", 19), ("S10-T1", 23))


def generated(trial_id: str, seed: int):
    """Return a trajectory from the bundled trial's generator style with another seed (not in the bundled set)."""
    tr = dataset.trial(trial_id)
    new_id = f"{trial_id}-seed{seed}"
    fresh = dataclasses.replace(tr, id=new_id, style=dataclasses.replace(tr.style, seed=seed))
    dataset._BY_ID[new_id] = fresh
    try:
        return dataset.generate(new_id)
    finally:
        del dataset._BY_ID[new_id]


def fly(traj, profile, controller: str, mode: str, iterations: int):
    """Return (scores dict, plan) of one mode; learned runs `hil.batch.learn` first."""
    from hil.batch.simulate import simulate_plan
    from hil.replay.plan import build_plan

    correction = None
    if mode == "learned":
        from hil.batch.learn import learn_emulator

        correction = learn_emulator(traj, profile, controller, iterations).correction.delta
    plan = build_plan(traj, profile, mode != "position", controller, correction=correction)
    out = simulate_plan(plan, profile, controller)
    y, ref = out.pos, plan.ref
    s = {"mse": [float(np.mean((y[:, k] - ref[:, k]) ** 2)) for k in (0, 2)],
         "dtw": [float(dtw.dtw_distance(ref[:, k], y[:, k])) for k in (0, 2)],
         "lag": [lag(plan.t, ref[:, k], y[:, k]) for k in (0, 2)],
         "breach": out.breaches.fence + out.breaches.floor}
    return s, plan


def main(argv: list[str]) -> None:
    from safety.profile import DEFAULT_PROFILE as profile
    from trajectories import load_trajectory

    quick = "--quick" in argv
    if "--fresh" in argv:
        trajs = [generated(t, s) for t, s in FRESH]
    else:
        ids = ("S2-T4", "S7-T2", "S10-T1", "S9-T2") if quick else dataset.bundled_ids()
        trajs = [load_trajectory(i) for i in ids]
    iterations = 3 if quick else 10
    print(f"{'trial':<14} {'mode':<11} {'best':<9} {'MSE x':>8} {'MSE z':>8} {'DTW x':>7} {'DTW z':>7} "
          f"{'lag x':>6} {'lag z':>6} {'ratio x':>8} {'ratio z':>8} breach")
    for traj in trajs:
        t0 = time.perf_counter()
        best = {}
        for mode in ("position", "feedforward", "learned"):
            runs = {c: fly(traj, profile, c, mode, iterations) for c in CONTROLLERS}
            c = min(runs, key=lambda k: sum(runs[k][0]["mse"]))
            best[mode] = (c, runs[c][0], runs[c][1])
        base = best["position"][1]["mse"]
        for mode, (c, s, _) in best.items():
            rx, rz = base[0] / s["mse"][0], base[1] / s["mse"][1]
            print(f"{traj.id:<14} {mode:<11} {c:<9} {s['mse'][0] * 1e3:>8.4f} {s['mse'][1] * 1e3:>8.4f} "
                  f"{s['dtw'][0]:>7.3f} {s['dtw'][1]:>7.3f} {s['lag'][0]:>6.3f} {s['lag'][1]:>6.3f} "
                  f"{rx:>8.1f} {rz:>8.1f} {s['breach']}")
        admitted = _verdicts(traj, profile, best["feedforward"][2], time.perf_counter() - t0)
        _targets(traj.id, best, admitted)


def _targets(trial: str, best: dict, admitted: bool) -> None:
    """Record the tracking targets for one trial (`python -m bench tracking --check`)."""
    from bench import target

    base, ff, learned = (best[m][1] for m in ("position", "feedforward", "learned"))
    r_ff = min(base["mse"][k] / ff["mse"][k] for k in (0, 1))
    r_le = min(base["mse"][k] / learned["mse"][k] for k in (0, 1))
    target(f"{trial} feedforward never worse (min ratio x, z)", r_ff, 1.0, higher_is_better=True)
    if admitted:
        target(f"{trial} feedforward MSE ratio (min of x, z)", r_ff, 10.0, higher_is_better=True)
        target(f"{trial} learned MSE ratio (min of x, z)", r_le, 30.0, higher_is_better=True)
    target(f"{trial} feedforward residual lag [s]", max(abs(v) for v in ff["lag"]), 0.05, higher_is_better=False)
    target(f"{trial} breaches and floor contacts", sum(best[m][1]["breach"] for m in best), 0, higher_is_better=False)


def _verdicts(traj, profile, plan, wall: float) -> bool:
    from safety.guard import Guard
    from safety.placement import place

    placed = place(traj, profile)
    g = Guard(profile).apply_path(placed.t, placed.pos)
    shift = float(np.max(np.linalg.norm(g.pos - Guard(profile).geofence.clamp_path(placed.pos), axis=1)))
    dev = plan.feasible.max_deviation_m
    lim = profile.limits.max_deviation
    print(f"{traj.id:<14} check: before (guard shaping) {shift * 1e3:.1f} mm {'REFUSED' if shift > lim else 'pass'}, "
          f"after (feasible) {dev * 1e3:.1f} mm {'REFUSED' if dev > lim else 'pass'} (max_deviation {lim * 1e3:.0f} mm); "
          f"{wall:.1f} s", flush=True)
    return dev <= lim
