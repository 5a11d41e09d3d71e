"""Position-only vs feedforward vs learned, per controller, on the bundled trials and on trials the tuning never saw.

    python -m bench tracking                 # the 13 bundled trials, every controller, 10 learning iterations
    python -m bench tracking --fresh         # 6 generated trials (trajectories.dataset with other seeds)
    python -m bench tracking --quick         # 4 bundled trials, 3 learning iterations
    python -m bench tracking --trials=S2-T4,S9-T2 --controllers=pid,lee
    python -m bench tracking --check         # exit 1 when a target below is missed

Per trial and controller: MSE x/z (1e-3 m^2), DTW x/z (m) and lag x/z (s)
of each mode against the ankle path, and the MSE ratio position/mode; per
trial `hil check`'s shaping verdict (the feasible reference's deviation
against max_deviation). The summary gives, per controller and mode, the
median MSE ratio and median DTW per axis, and on how many trial-axes DTW is
higher than position-only's. Targets, for EVERY controller: feedforward >=
10x and learned >= 30x on every trial whose feasible reference is within
max_deviation, both axes; feedforward and learned never worse in MSE and
never higher in DTW than position-only on any axis; residual lag < 0.05 s;
no breach, no floor contact.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from hil.scoring import dtw
from hil.scoring.metrics import lag
from trajectories import dataset

CONTROLLERS = ("pid", "mellinger", "lee")
MODES = ("position", "feedforward", "learned")
FRESH = (("S1-T1", 7), ("S5-T2", 11), ("S7-T2", 13), ("S2-T4", 17), ("S6-T1", 19), ("S10-T1", 23))
QUICK = ("S2-T4", "S7-T2", "S10-T1", "S9-T2")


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
         "start": float(np.linalg.norm(y[0] - ref[0])),
         "breach": out.breaches.fence + out.breaches.floor}
    return s, plan


def _option(argv: list[str], name: str) -> list[str] | None:
    """Return the comma-separated values of ``name=a,b`` in ``argv`` (bench's runner takes only dashed flags)."""
    for a in argv:
        if a.startswith(name + "="):
            return a.split("=", 1)[1].split(",")
    return None


def main(argv: list[str]) -> None:
    from safety.profile import DEFAULT_PROFILE as profile
    from trajectories import load_trajectory

    quick = "--quick" in argv
    if "--fresh" in argv:
        trajs = [generated(t, s) for t, s in FRESH]
    else:
        ids = _option(argv, "--trials") or (QUICK if quick else dataset.bundled_ids())
        trajs = [load_trajectory(i) for i in ids]
    controllers = tuple(_option(argv, "--controllers") or CONTROLLERS)
    iterations = 3 if quick else 10
    print(f"{'trial':<14} {'ctrl':<9} {'mode':<11} {'MSE x':>8} {'MSE z':>8} {'DTW x':>7} {'DTW z':>7} "
          f"{'lag x':>6} {'lag z':>6} {'ratio x':>8} {'ratio z':>8} {'start mm':>8} breach")
    rows: dict[tuple[str, str, str], dict] = {}
    admitted: dict[str, bool] = {}
    for traj in trajs:
        t0 = time.perf_counter()
        for c in controllers:
            runs = {m: fly(traj, profile, c, m, iterations) for m in MODES}
            base = runs["position"][0]["mse"]
            for m, (s, _) in runs.items():
                rows[(traj.id, c, m)] = s
                rx, rz = base[0] / s["mse"][0], base[1] / s["mse"][1]
                print(f"{traj.id:<14} {c:<9} {m:<11} {s['mse'][0] * 1e3:>8.4f} {s['mse'][1] * 1e3:>8.4f} "
                      f"{s['dtw'][0]:>7.3f} {s['dtw'][1]:>7.3f} {s['lag'][0]:>6.3f} {s['lag'][1]:>6.3f} "
                      f"{rx:>8.1f} {rz:>8.1f} {s['start'] * 1e3:>8.1f} {s['breach']}", flush=True)
        admitted[traj.id] = _verdict(traj, profile, runs["feedforward"][1], time.perf_counter() - t0)
    _summary(rows, [t.id for t in trajs], controllers, admitted)
    for (trial, c, m), s in rows.items():
        if m != "position":
            _targets(trial, c, m, rows[(trial, c, "position")], s, admitted[trial])


def _summary(rows: dict, trials: list[str], controllers: tuple[str, ...], admitted: dict[str, bool]) -> None:
    """Print per controller and mode: median MSE ratio and DTW per axis (admitted trials), DTW losses (all)."""
    print(f"\nsummary over {sum(admitted.values())} admitted of {len(trials)} trials (median; DTW worse: trial-axes "
          f"with DTW above position-only's, all trials)")
    print(f"{'ctrl':<9} {'mode':<11} {'ratio x':>8} {'ratio z':>8} {'min ratio':>9} {'DTW x':>7} {'DTW z':>7} "
          f"{'DTW worse':>9}")
    for c in controllers:
        for m in MODES:
            ok = [t for t in trials if admitted[t]]
            ratio = [[rows[(t, c, 'position')]['mse'][k] / rows[(t, c, m)]['mse'][k] for t in ok] for k in (0, 1)]
            dtws = [[rows[(t, c, m)]['dtw'][k] for t in ok] for k in (0, 1)]
            worse = sum(rows[(t, c, m)]['dtw'][k] > rows[(t, c, 'position')]['dtw'][k]
                        for t in trials for k in (0, 1))
            lo = min(min(r) for r in ratio) if ok else float("nan")
            print(f"{c:<9} {m:<11} {np.median(ratio[0]):>8.1f} {np.median(ratio[1]):>8.1f} {lo:>9.1f} "
                  f"{np.median(dtws[0]):>7.3f} {np.median(dtws[1]):>7.3f} {worse:>9d}")


def _targets(trial: str, c: str, mode: str, base: dict, s: dict, admitted: bool) -> None:
    """Record the tracking targets of one trial, controller and mode (`python -m bench tracking --check`)."""
    from bench import target

    ratio = min(base["mse"][k] / s["mse"][k] for k in (0, 1))
    dtw_excess = max(s["dtw"][k] - base["dtw"][k] for k in (0, 1))
    name = f"{trial} {c} {mode}"
    target(f"{name} MSE never worse (min ratio x, z)", ratio, 1.0, higher_is_better=True)
    target(f"{name} DTW excess over position-only (max of x, z) [m]", dtw_excess, 0.0, higher_is_better=False)
    if admitted:
        target(f"{name} MSE ratio (min of x, z)", ratio, 10.0 if mode == "feedforward" else 30.0,
               higher_is_better=True)
    if mode == "feedforward":
        target(f"{name} residual lag [s]", max(abs(v) for v in s["lag"]), 0.05, higher_is_better=False)
    target(f"{name} breaches and floor contacts", s["breach"], 0, higher_is_better=False)


def _verdict(traj, profile, plan, wall: float) -> bool:
    """Print `hil check`'s shaping verdicts of ``traj``; return whether the feasible reference is admitted."""
    from safety.guard import Guard
    from safety.placement import place

    placed = place(traj, profile)
    g = Guard(profile).apply_path(placed.t, placed.pos)
    shift = float(np.max(np.linalg.norm(g.pos - Guard(profile).geofence.clamp_path(placed.pos), axis=1)))
    dev = plan.feasible.max_deviation_m
    lim = profile.limits.max_deviation
    print(f"{traj.id:<14} check: before (guard shaping) {shift * 1e3:.1f} mm {'REFUSED' if shift > lim else 'pass'}, "
          f"after (feasible) {dev * 1e3:.1f} mm {'REFUSED' if dev > lim else 'pass'} "
          f"(max_deviation {lim * 1e3:.0f} mm); {wall:.1f} s", flush=True)
    return dev <= lim
