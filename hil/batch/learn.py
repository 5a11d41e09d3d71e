"""Iterative learning control on the setpoint corrections (`hil learn`).

A replay is repeated: the same trajectory, the same vehicle. What went wrong
in run j is known in full afterwards, so run j+1 can send corrected setpoints
(Bristow, Tharayil & Alleyne 2006, "A survey of iterative learning control"):

    c_{j+1} = (u_j - u_ff) + GAIN * H^+ (r - y_j)

with r the feasible reference (`safety.feasible`), y_j the measured path of
run j, u_ff the feedforward command (`hil.replay.tracking.command`), u_j the
setpoints the guard actually passed in run j (so a correction the guard cut
is not wound up further), and H^+ the regularised inverse of the identified
response model (`hil.replay.delay`), smoothed ``SMOOTH`` times more than the
feedforward's (the learning filter: model-inversion ILC converges in a few
iterations where the model is right and is damped where it is not). Learning
is toward the feasible reference, not the raw ankle path: a correction that
asks the vehicle for more than it can fly is exactly what ILC must not learn.

On the emulator, ``learn_emulator`` runs the iterations in-process and keeps
the correction of the best iteration (MSE against the ankle path, x + z):
ILC on a nonlinear loop is not monotone on every trial, and a lab should not
fly a worse correction than one it already saw. With recorded run
directories (``learn_from_runs``), each run's error updates the correction it
flew with (its ``correction.csv``, or none); several runs are averaged. A
recorded run is data from outside: a measured sample no flight inside the fence
can have made (outside the fence, or a jump faster than ``JUMP_SPEED_MPS``) is
refused naming the file and line, as is a learned correction beyond the bound
of CORRECTION.csv (`hil.inputs.correction.MAX_CORRECTION_M`): learning never
writes an outlier into a correction.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from hil.batch.simulate import estimate_model, vehicle_params
from hil.inputs.correction import Correction, bound_problem, check_fits, read_correction
from hil.replay.delay import AXES, AXIS_INDEX, MODEL_S_OTHER, identify_series
from hil.replay.plan import Plan, build_plan
from hil.replay.tracking import command, invert, smoothing
from hil.rundir.directory import CORRECTION_CSV, FLIGHT_CSV, METRICS_JSON, read_flight_csv, read_json_file
from safety.guard import Guard
from trajectories.errors import InputError

if TYPE_CHECKING:
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory

GAIN = 0.5  # learning gain: half the model-predicted correction per iteration (robust to a 2x model error)
SMOOTH = 3.0  # the learning filter's smoothness penalty, relative to the feedforward's MU
# m/s between two measured samples: a Crazyflie tops out near 5 m/s in free flight, a replay asks <= 1 m/s
# (profile limits.max_speed); a faster jump is a glitch of the recording (mocap swap, edited file), not flight
JUMP_SPEED_MPS = 10.0


@dataclass(frozen=True)
class Iteration:
    """One learning iteration: scores against the ankle path."""

    index: int  # 0 = feedforward without correction
    mse_x: float  # m^2
    mse_z: float  # m^2
    guard_shift_m: float  # m, farthest the guard moved a setpoint
    mse_y: float | None = None  # m^2, of a 3D trajectory (its reference moves in y); None: planar


@dataclass(frozen=True, eq=False)
class LearnResult:
    """The learned correction and how learning went."""

    correction: Correction
    history: tuple[Iteration, ...]  # empty when learned from runs
    best: int  # index of the iteration whose correction is kept (-1: from runs)


def _update(plan: Plan, sent: np.ndarray, meas: np.ndarray) -> np.ndarray:
    """Return the next correction from the setpoints ``sent`` and the positions ``meas`` of one run of ``plan``."""
    assert plan.feasible is not None and plan.model is not None  # a feedforward plan (build_plan, True)
    base = command(plan.t, plan.feasible.pos, plan.model).pos
    corr = np.asarray(sent, dtype=np.float64) - base
    corr[:, 1] = 0.0
    m = plan.model.resample(float(np.median(np.diff(plan.t))))
    for a in AXES:
        k = AXIS_INDEX[a]
        mu = smoothing(plan.model.controller, a) * SMOOTH
        corr[:, k] += GAIN * invert(m.taps[a], plan.feasible.pos[:, k] - meas[:, k], mu)
    if np.ptp(plan.ref[:, 1]) > 0.0:  # a 3D trajectory: y learns through the x model, as its feedforward does
        corr[:, 1] = np.asarray(sent, dtype=np.float64)[:, 1] - base[:, 1] + GAIN * invert(
            m.taps["x"], plan.feasible.pos[:, 1] - meas[:, 1], smoothing(plan.model.controller, "x") * SMOOTH)
    return corr


def learn_emulator(traj: Trajectory, profile: LabProfile, controller: str, iterations: int,
                   progress: Callable[[Iteration], None] | None = None) -> LearnResult:
    """Return the correction learned over ``iterations`` in-process runs (plus the uncorrected one)."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import simulate_track

    plan = build_plan(traj, profile, True, controller)
    assert plan.feasible is not None and plan.model is not None  # a feedforward plan
    params = vehicle_params(profile)
    estimate = estimate_model(profile)
    corr = np.zeros_like(plan.ref)
    history: list[Iteration] = []
    best_k, best_score, best_corr = 0, np.inf, corr
    for j in range(iterations + 1):
        cmd = command(plan.t, plan.feasible.pos, plan.model, correction=corr)
        g = Guard(profile).apply_path(plan.t, cmd.pos, cmd.vel, cmd.acc)  # as guarded_path does for a Plan
        y = simulate_track(params, controller, g.t, g.pos, vel=g.vel, acc=g.acc, estimate=estimate).pos
        mse_y = float(np.mean((y[:, 1] - plan.ref[:, 1]) ** 2)) if np.ptp(plan.ref[:, 1]) > 0.0 else None
        it = Iteration(j, float(np.mean((y[:, 0] - plan.ref[:, 0]) ** 2)),
                       float(np.mean((y[:, 2] - plan.ref[:, 2]) ** 2)), float(g.stats.max_shift_m), mse_y)
        history.append(it)
        if progress is not None:
            progress(it)
        score = it.mse_x + it.mse_z + (it.mse_y or 0.0)
        if score < best_score:
            best_k, best_score, best_corr = j, score, corr
        corr = _update(plan, g.pos, y)
    c = Correction(traj.id, controller, plan.t.copy(), best_corr.copy())
    return LearnResult(c, tuple(history), best_k)


def learn_from_runs(traj: Trajectory, profile: LabProfile, controller: str, runs: Sequence[str | Path]) -> LearnResult:
    """Return the correction learned from recorded run directories of ``traj`` flown by ``controller``."""

    plan = build_plan(traj, profile, True, controller)
    assert plan.feasible is not None and plan.model is not None  # a feedforward plan
    updates = []
    for r in runs:
        d = Path(r)
        meta = _metadata(d / METRICS_JSON)
        for key, want in (("trajectory", traj.id), ("controller", controller)):
            if meta.get(key) != want:
                raise InputError(f"{d / METRICS_JSON}: {key} is {meta.get(key)!r}, learning for {want!r}")
        flight = read_flight_csv(d / FLIGHT_CSV)
        if flight.n != plan.t.shape[0]:
            raise InputError(f"{d / FLIGHT_CSV}: {flight.n} rows, the trajectory has {plan.t.shape[0]} setpoints "
                             f"(an aborted run cannot be learned from)")
        check_samples(d / FLIGHT_CSV, np.asarray(flight.t), np.asarray(flight.meas), profile)
        flown = np.zeros_like(plan.ref)
        if (d / CORRECTION_CSV).exists():
            flown = check_fits(read_correction(d / CORRECTION_CSV), traj.id, controller, plan.t)
        sent = command(plan.t, plan.feasible.pos, plan.model, correction=flown).pos
        update = _update(plan, sent, np.asarray(flight.meas))
        why = bound_problem(update)
        if why is not None:
            raise InputError(f"{d}: the correction learned from this run is out of bounds ({why}): its "
                             f"flight.csv is not a flight the correction can explain")
        updates.append(update)
    corr = np.mean(updates, axis=0)
    return LearnResult(Correction(traj.id, controller, plan.t.copy(), corr), (), -1)


def _metadata(path: Path) -> dict[str, Any]:
    """Return a run's metrics.json as a mapping (trajectory, controller, mode); InputError naming it otherwise."""

    meta = read_json_file(path, "metrics.json of a run directory")
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def check_samples(path: Path, t: np.ndarray, meas: np.ndarray, profile: Any) -> None:
    """Raise InputError naming ``path`` and the line of the first measured sample no flight can have made."""
    lo, hi = np.asarray(profile.fence.min), np.asarray(profile.fence.max)
    outside = ((meas < lo) | (meas > hi)).any(axis=1)
    if outside.any():
        k = int(np.argmax(outside))
        p = meas[k]
        raise InputError(f"{path}: line {k + 2}: measured ({p[0]:g}, {p[1]:g}, {p[2]:g}) m is outside the fence "
                         f"{profile.fence.min}..{profile.fence.max} m: not learned from (an outlier, or a run that "
                         f"left the fence)")
    if t.shape[0] > 1:
        speed = np.linalg.norm(np.diff(meas, axis=0), axis=1) / np.maximum(np.diff(t), 1e-9)
        if (speed > JUMP_SPEED_MPS).any():
            k = int(np.argmax(speed > JUMP_SPEED_MPS)) + 1
            raise InputError(f"{path}: line {k + 2}: the measured position jumps at {speed[k - 1]:.3g} m/s from "
                             f"the previous row (over {JUMP_SPEED_MPS:g} m/s): an outlier, not learned from")


def identify_run(directory: str | Path) -> Any:
    """Return the `hil.replay.delay.ResponseModel` of a recorded run directory (flight.csv reference -> measured).

    InputError naming the file when the run is unusable (unreadable, too short, non-finite).
    """

    d = Path(directory)
    flight = read_flight_csv(d / FLIGHT_CSV)
    meta = _metadata(d / METRICS_JSON)
    need = int(4 * MODEL_S_OTHER * 30)
    if flight.n < need:
        raise InputError(f"{d / FLIGHT_CSV}: {flight.n} rows, too short to identify a response (need >= {need})")
    if not (np.all(np.isfinite(flight.ref)) and np.all(np.isfinite(flight.meas))):
        raise InputError(f"{d / FLIGHT_CSV}: non-finite values")
    ff = str(meta.get("mode", "position")) != "position"
    return identify_series(np.asarray(flight.t), np.asarray(flight.ref), np.asarray(flight.meas),
                           str(meta.get("controller", "unknown")), ff, f"run {d}")
