"""One evaluation of `hil tune`: a gain set flown over the whole trial set, scored, its constraints measured.

This is the worker side of a tuning study. What an evaluation costs is the
simulation of every trial (~0.2 us per 1 kHz physics tick, compiled; the
trials all settle on the same origin with the same gains, so the settled
hover is flown once per evaluation, firmware_model/crazyflie/simulator.py, settle) plus
scoring; everything else is paid once per worker process and reused: the
trajectories are loaded, placed and passed through the safety guard once per
``TrialSet`` (cached in ``_PREPARED``), and the kernels are loaded once per
process (the executor warms its workers). A task carries a batch of gain
sets (the executor's chunks of ``evaluate_one`` items), so the per-task
overhead is shared by many evaluations.

Each trial is the same path `hil simulate` flies (placed setpoints through
the guard, held between frames), cut to its first ``window_s`` seconds
(None: whole) after ``settle_s`` of hover. Scores are against the placed
ankle path, as in the paper.

Constraints (feasible when every value is <= 0):

- ``saturation``: the largest fraction of track ticks, over the trials, with a
  motor at the PWM cap, minus ``max_saturation``;
- ``hover``: a 5 cm step in x and z from hover at the first trial's start;
  the distance from the target after ``HOVER_S`` minus ``HOVER_TOL_M``
  (unstable or too slow to settle: positive);
- ``fence``: how far (m) the true position left the lab's fence box at any
  tick of any trial (0 inside).

A gain set that makes the vehicle diverge gets ``DIVERGED`` as its objective
and every constraint violated. While searching, a set stops at the first
trial over the saturation bound (``stop_on_violation``): it is infeasible
whatever the other trials do, and its objective is the mean over the trials
flown (``Evaluation.flown``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hil.batch.simulate import estimate_model, vehicle_params
from hil.replay.plan import build_plan, guarded_path
from hil.scoring.dtw import dtw_distance
from hil.scoring.metrics import lag, mse
from safety.profile import load_profile
from trajectories import load_trajectory
from trajectories.errors import FlightAborted

if TYPE_CHECKING:
    from firmware_model.crazyflie.estimate import EstimateModel
    from firmware_model.crazyflie.params import CrazyflieParams

OBJECTIVES = ("mse", "dtw", "lag")
HOVER_STEP_M = 0.05  # m, step in x and z of the hover check
HOVER_S = 3.0  # s, the hover check's length
HOVER_TOL_M = 0.01  # m, distance from the step's target allowed at its end (20 % of the step)
DIVERGED = 1e3  # objective of a gain set under which the vehicle diverged


@dataclass(frozen=True)
class TrialSet:
    """What an evaluation flies (picklable, hashable: the workers' cache key)."""

    specs: tuple[str, ...]  # trajectory specs (bundled ids or CSV paths)
    controller: str
    feedforward: bool
    profile_path: str | None
    window_s: float | None  # s of each trial flown (None: the whole trial)
    settle_s: float  # s of hover before each trial
    max_saturation: float  # fraction of ticks with a motor at the PWM cap allowed
    stop_on_violation: bool = True  # stop flying the set at the first trial over the saturation bound


@dataclass(frozen=True)
class Evaluation:
    """The result of one gain set over a TrialSet."""

    objective: float  # the chosen objective (mse: m^2, dtw: m, lag: s), mean over trials
    constraints: tuple[float, float, float]  # (saturation, hover, fence), feasible when all <= 0
    scores: dict[str, tuple[float, ...]]  # metric -> per-trial value (the objective's, and any asked for)
    saturation: tuple[float, ...]  # per trial, fraction of ticks with a motor at the cap
    error: str | None = None  # why the vehicle diverged, if it did
    flown: int = 0  # trials flown (fewer than the set when stopped at a saturation violation)

    @property
    def feasible(self) -> bool:
        """True when every constraint holds and nothing diverged."""
        return self.error is None and all(c <= 0.0 for c in self.constraints)


@dataclass(frozen=True, eq=False)
class _Trial:
    id: str
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray | None
    acc: np.ndarray | None
    ref: np.ndarray  # (n, 3) m: the placed ankle path at the setpoint instants


@dataclass(frozen=True, eq=False)
class _Prepared:
    trials: tuple[_Trial, ...]
    params: CrazyflieParams  # with the profile's [vehicle] overrides
    estimate: EstimateModel  # of the profile's [estimate] table
    fence_lo: np.ndarray
    fence_hi: np.ndarray


_PREPARED: dict[TrialSet, _Prepared] = {}


def _cut(trial: _Trial, window_s: float | None) -> _Trial:
    if window_s is None:
        return trial
    n = max(2, int(np.searchsorted(trial.t, trial.t[0] + window_s, side="right")))

    def part(a: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(a[:n])

    def maybe(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else part(a)

    return _Trial(trial.id, part(trial.t), part(trial.pos), maybe(trial.vel), maybe(trial.acc), part(trial.ref))


def prepare(ts: TrialSet) -> _Prepared:
    """Return the trial set's guarded setpoints, placed and cut, computed once per process."""
    got = _PREPARED.get(ts)
    if got is not None:
        return got

    profile = load_profile(ts.profile_path)
    trials = []
    for spec in ts.specs:
        traj = load_trajectory(spec)
        plan = build_plan(traj, profile, ts.feedforward)
        g = guarded_path(plan, profile)  # the setpoints `hil simulate` flies
        trials.append(_cut(_Trial(traj.id, np.asarray(g.t), np.asarray(g.pos), g.vel, g.acc, plan.ref), ts.window_s))
    got = _Prepared(tuple(trials), vehicle_params(profile), estimate_model(profile),
                    np.asarray(profile.fence.min, dtype=float), np.asarray(profile.fence.max, dtype=float))
    _PREPARED[ts] = got
    return got


def hover_error(params: CrazyflieParams, estimate: EstimateModel, controller: str, start: np.ndarray,
                gains: dict[str, float]) -> float:
    """Return the distance (m) from target HOVER_S after a HOVER_STEP_M step in x and z from hover at ``start``."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import simulate_track

    target = start + np.array([HOVER_STEP_M, 0.0, HOVER_STEP_M])
    t = np.arange(0.0, HOVER_S + 1e-9, 0.02)  # streamed at 50 Hz: the commander's watchdog stays quiet
    pos = np.vstack([start, np.tile(target, (t.shape[0] - 1, 1))])  # hover at start, then the step
    track = simulate_track(params, controller, t, pos, estimate=estimate, settle_s=0.0, gains=gains)
    return float(np.linalg.norm(track.pos[-1] - target))


def _score(trial: _Trial, meas: np.ndarray, metric: str) -> float:
    """Return ``metric`` of one trial: the mean over x and z of MSE (m^2), DTW (m) or |lag| (s)."""
    ref = trial.ref
    if metric == "mse":
        return 0.5 * (mse(ref[:, 0], meas[:, 0]) + mse(ref[:, 2], meas[:, 2]))
    if metric == "lag":
        t = trial.t - trial.t[0]
        return 0.5 * (abs(lag(t, ref[:, 0], meas[:, 0])) + abs(lag(t, ref[:, 2], meas[:, 2])))

    return 0.5 * (dtw_distance(ref[:, 0], meas[:, 0]) + dtw_distance(ref[:, 2], meas[:, 2]))


def evaluate(ts: TrialSet, objective: str, gains: dict[str, float], metrics: tuple[str, ...] = ()) -> Evaluation:
    """Fly every trial of ``ts`` with ``gains`` (emulated gain names) and return the Evaluation.

    Only the objective's metric is computed per trial, and those of ``metrics`` (for reports).
    """
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import simulate_track

    prep = prepare(ts)
    wanted = tuple(dict.fromkeys((objective, *metrics)))
    scores: dict[str, list[float]] = {m: [] for m in wanted}
    sats, out_m = [], 0.0
    try:
        hover = hover_error(prep.params, prep.estimate, ts.controller, prep.trials[0].pos[0], gains) - HOVER_TOL_M
        for tr in prep.trials:
            track = simulate_track(prep.params, ts.controller, tr.t, tr.pos, vel=tr.vel, acc=tr.acc,
                                   estimate=prep.estimate, settle_s=ts.settle_s, gains=gains)
            ticks = max(1, int(round((tr.t[-1] - tr.t[0]) * 1000.0)))
            sats.append(track.saturated_ticks / ticks)
            out_m = max(out_m, float(np.max(prep.fence_lo - np.asarray(track.pos_min))),
                        float(np.max(np.asarray(track.pos_max) - prep.fence_hi)))
            for m in wanted:
                scores[m].append(_score(tr, track.pos, m))
            if ts.stop_on_violation and sats[-1] > ts.max_saturation:
                break  # infeasible already: the sampler ranks it by its violations, the rest would not change that
    except FlightAborted as exc:  # the vehicle diverged under these gains
        return Evaluation(DIVERGED, (1.0, 1.0, 1.0), {}, (), error=str(exc))
    if not (math.isfinite(hover) and all(math.isfinite(v) for vs in scores.values() for v in vs)):
        return Evaluation(DIVERGED, (1.0, 1.0, 1.0), {}, (), error="non-finite score")
    cons = (max(sats) - ts.max_saturation, hover, out_m)
    return Evaluation(float(np.mean(scores[objective])), cons, {m: tuple(v) for m, v in scores.items()}, tuple(sats),
                      flown=len(sats))


def evaluate_one(item: tuple[TrialSet, str, tuple[tuple[str, float], ...], tuple[str, ...]]) -> Evaluation:
    """Evaluate one (trial set, objective, gain set, extra metrics) item (the executor's unit; it chunks them)."""
    ts, objective, gains, metrics = item
    return evaluate(ts, objective, dict(gains), metrics)
