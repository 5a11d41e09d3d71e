"""One in-process run: trajectory -> place -> (feasible reference -> inverse response) -> guard -> simulate_track.

This is the paper's simulation pipeline without MAVLink (`hil simulate`, and
each run of `hil campaign`). Setpoints change at the trajectory's frame rate
and are held between frames, as the paper streamed them; the guard stands
between every setpoint and the simulator, as it does in `hil fly`.

- position mode: setpoint k = the placed ankle position of frame k (raw, as
  the paper sent the digitized positions).
- feedforward mode (``--feedforward``): the feasible reference
  (`safety.feasible`) through the inverse of the vehicle's identified
  response (`hil.replay.tracking`, `hil.replay.delay`): anticipating setpoints, with
  velocity and acceleration for mellinger and lee; pid gets the positions.
- learned mode (``--correction FILE``): feedforward plus a correction learned
  by `hil learn`.

The vehicle starts settled within 2 mm of the first setpoint. Its true
position is watched like `hil fly` watches telemetry: outside the fence or on
the floor is a breach (metrics.json ``safety``, report), and the run exits 1
after writing its run directory.

metrics.json of an in-process run: ``vehicle`` "in-process",
``setpoint_rate_hz`` the trajectory's fps, ``send_jitter_ms`` null values
(nothing is sent: each setpoint is applied exactly at its physics tick);
``feasible`` (CONTRACT "Additions"), and ``feedforward`` (the identified
delay and model) outside position mode.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.crazyflie.params import crazyflie2
from firmware_model.options import Controller
from hil.inputs.correction import check_fits, read_correction, write_correction
from hil.replay.plan import RunMode, build_plan, fence_problem, guarded_path
from hil.replay.tracking import feasible_scores
from hil.rundir.directory import CORRECTION_CSV, FEASIBLE_CSV, Metrics, RunWriter, fence_record, write_feasible_csv
from hil.rundir.params import simulate_record, write_params
from safety.envelope import VehicleEnvelope, check
from safety.profile import LabProfile, load_profile
from trajectories import load_trajectory
from trajectories.errors import FlightAborted, SafetyRefusal, parse_choice
from trajectories.trajectory import Trajectory

if TYPE_CHECKING:
    from hil.inputs.correction import Correction
    from hil.replay.plan import Plan
    from safety.guarded import GuardedPath

VEHICLE = "in-process"


@dataclass(frozen=True)
class RunSpec:
    """What one in-process run flies; every field already validated by `prepare`."""

    trajectory: Trajectory
    controller: Controller
    feedforward: bool
    profile: LabProfile
    correction: Correction | None = None  # learned mode: checked against the trajectory
    gains: tuple[tuple[str, float], ...] = ()  # controller gain overrides (Simulator.set_gain names), from --gains

    @property
    def mode(self) -> RunMode:
        """Return the metrics.json mode."""
        return RunMode.LEARNED if self.correction is not None else RunMode.of(self.feedforward)


@dataclass(frozen=True)
class SimulateResult:
    """A finished in-process run."""

    directory: Path
    metrics: Metrics
    sim_wall_s: float  # s, wall time of simulate_track alone
    steps: int  # physics ticks simulated (1 kHz), settling included
    guard_max_shift_m: float  # m, farthest the guard moved a setpoint from the placed trajectory
    max_deviation_m: float  # m, the profile's limits.max_deviation (what `hil check` allows)


def prepare(spec: str, controller: str, feedforward: bool, profile_path: str | None,
            gains: tuple[tuple[str, float], ...] = (), correction_path: str | None = None) -> RunSpec:
    """Return a validated RunSpec: trajectory loaded, controller known, profile, [vehicle], correction valid."""
    traj = load_trajectory(spec)
    chosen = parse_choice(Controller, controller, "--controller", "controller")
    profile = load_profile(profile_path)
    vehicle_params(profile)  # [vehicle] errors surface before anything runs
    estimate_model(profile)  # and [estimate] ones
    correction = None
    if correction_path is not None:
        correction = read_correction(correction_path)
        check_fits(correction, traj.id, str(chosen), np.asarray(traj.t) - float(traj.t[0]))
    return RunSpec(trajectory=traj, controller=chosen, feedforward=feedforward or correction is not None,
                   profile=profile, correction=correction, gains=tuple(gains))


def vehicle_params(profile: LabProfile):
    """Return the Crazyflie parameters with the profile's [vehicle] overrides (InputError naming the key)."""
    return crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")


def estimate_model(profile: LabProfile):
    """Return the estimate/delay model of the profile's [estimate] table (InputError naming the key)."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.estimate import EstimateModel

    return EstimateModel.from_mapping(profile.estimate, where=f"{profile.source}: [estimate]")


def warm_up(controller_names: tuple[str, ...] | list[str]) -> None:
    """Load (or compile) the simulator kernel of each controller now, with a two-setpoint run.

    A campaign calls this before forking its workers, so they inherit the
    compiled code instead of each loading it from numba's cache again.
    """
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import Simulator, simulate_track

    t = np.array([0.0, 0.01])
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    for name in controller_names:
        simulate_track(crazyflie2(), name, t, pos, settle_s=0.0)
        Simulator(crazyflie2(), name).step(1)  # run_ticks too: the settling before every track steps with it


FLOOR_CONTACT_M = 0.01  # m above the floor: a position this low is floor contact


@dataclass(frozen=True)
class Breaches:
    """Where the simulated vehicle (true position, at the setpoint instants) left the safe space."""

    fence: int  # samples outside the fence (the profile's box, not minus the margin)
    floor: int  # samples within FLOOR_CONTACT_M of the floor
    first: str | None  # the first one, in words (None: none)

    @property
    def any(self) -> bool:
        """True when the vehicle breached the fence or touched the floor."""
        return self.fence > 0 or self.floor > 0


@dataclass(frozen=True, eq=False)
class PlanFlight:
    """The result of `simulate_plan`."""

    pos: np.ndarray  # (N, 3) m, true positions at the setpoint instants
    guarded: GuardedPath  # what was sent
    steps: int  # physics ticks (settling included)
    wall_s: float  # s, wall time of simulate_track
    breaches: Breaches


def watch(t: np.ndarray, pos: np.ndarray, profile: LabProfile, ground_z: float) -> Breaches:
    """Return the fence and floor breaches of the positions ``pos`` (N, 3) at times ``t`` (s)."""
    lo, hi = np.asarray(profile.fence.min), np.asarray(profile.fence.max)
    out = ((pos < lo) | (pos > hi)).any(axis=1)
    floor = pos[:, 2] <= ground_z + FLOOR_CONTACT_M
    first = None
    if out.any() or floor.any():
        k_out = int(np.argmax(out)) if out.any() else len(t)
        k_floor = int(np.argmax(floor)) if floor.any() else len(t)
        k = min(k_out, k_floor)
        p = pos[k]
        what = "outside the fence" if k == k_out else "on the floor"
        first = f"{what} at t={t[k]:.2f} s, position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m"
    return Breaches(int(out.sum()), int(floor.sum()), first)


def simulate_plan(plan: Plan, profile: LabProfile, controller: str,
                  gains: dict[str, float] | None = None) -> PlanFlight:
    """Fly a `hil.replay.plan.Plan` through the guard on the in-process emulator; return what happened."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.simulator import simulate_track

    guarded = guarded_path(plan, profile)
    params = vehicle_params(profile)
    t0 = time.perf_counter()
    track = simulate_track(params, controller, guarded.t, guarded.pos, vel=guarded.vel, acc=guarded.acc,
                           estimate=estimate_model(profile), gains=gains)
    wall = time.perf_counter() - t0
    pos = np.asarray(track.pos)
    return PlanFlight(pos, guarded, int(track.steps), wall, watch(plan.t, pos, profile, params.ground_z))


def run(spec: RunSpec, out_dir: str | Path, plots: bool = True) -> SimulateResult:
    """Fly ``spec`` in-process and write its run directory to ``out_dir``; return the result.

    Raises SafetyRefusal when the plan asks for a setpoint outside the fence minus its margin
    (`hil.replay.plan.fence_problem`: a correction that moves it there, say) or the guard refuses one,
    FlightAborted when the simulated vehicle diverges, or (after writing the
    run directory) when it breached the fence or touched the floor.
    """

    traj = spec.trajectory
    delta = None if spec.correction is None else spec.correction.delta
    plan = build_plan(traj, spec.profile, spec.feedforward, spec.controller, correction=delta)
    why = fence_problem(plan, spec.profile,
                        "" if spec.correction is None else f"the correction {spec.correction.source}")
    if why is not None:  # the guard would clamp these to a face for the whole run: nothing to score
        raise SafetyRefusal(f"{traj.id} {spec.controller}: {why}: refused, not simulated")
    flown = simulate_plan(plan, spec.profile, spec.controller, gains=dict(spec.gains))
    br = flown.breaches
    writer = RunWriter(out_dir, trajectory=traj, controller=spec.controller, mode=spec.mode, vehicle=VEHICLE)

    # the gains in force (--gains), not the defaults: `hil report` lists what differs from them
    write_params(writer.directory, simulate_record(vehicle_params(spec.profile), spec.controller, dict(spec.gains)))
    with writer:
        # ref is the placed ankle path (what the infant did), not the shaped copy.
        writer.add_many(plan.t, plan.ref, flown.pos)
        stats = flown.guarded.stats
        asked = np.asarray(flown.guarded.pos) if plan.feasible is None else plan.feasible.pos
        extra: dict[str, Any] = {
            "setpoint_rate_hz": float(traj.fps),
            "fence": fence_record(spec.profile),
            "safety": {"clamped": int(stats.clamped), "breaches": int(stats.breaches),
                       "failsafe": None if not br.any else f"breach: {br.first}",
                       "fence_breaches": br.fence, "floor_contacts": br.floor},
            "feasible": dict(feasible_scores(plan.t, asked, plan.ref, flown.pos),
                             kind="guard" if plan.feasible is None else "feasible"),
        }
        if plan.model is not None and plan.feasible is not None:  # a feedforward plan has both
            extra["feedforward"] = plan.model.as_dict()
            write_feasible_csv(writer.directory / FEASIBLE_CSV, plan.t, plan.feasible.pos)
        if spec.correction is not None:
            write_correction(writer.directory / CORRECTION_CSV, spec.correction)
        metrics = writer.finish(extra, plots=plots)
    if br.any:
        raise FlightAborted(f"{traj.id} {spec.controller}: the vehicle left the safe space: {br.first} "
                            f"({br.fence} samples outside the fence, {br.floor} on the floor; "
                            f"run directory: {writer.directory})")
    return SimulateResult(directory=writer.directory, metrics=metrics, sim_wall_s=flown.wall_s, steps=flown.steps,
                     guard_max_shift_m=float(stats.max_shift_m), max_deviation_m=spec.profile.limits.max_deviation)


def summary_table(result: SimulateResult, refusal: str | None = None) -> str:
    """Return a short plain-text table of a run's scores (for the terminal).

    ``refusal``: why `hil check` refuses the trial with this profile (`envelope_check`), said as a note.
    """
    m = result.metrics
    lines = [
        f"{m.trajectory} {m.controller} ({m.mode}, {m.vehicle})",
        f"{'axis':<5} {'MSE [1e-3 m^2]':>15} {'DTW [m]':>9} {'lag [s]':>8}",
    ]
    for a in ("x", "y", "z") if "y" in m.mse else ("x", "z"):  # y: a 3D run
        mse, dtw, lag = m.mse[a], m.dtw[a], m.lag_s[a]
        lines.append(f"{a:<5} {_f(mse, 1e3):>15} {_f(dtw):>9} {_f(lag):>8}")
    s = m.safety
    lines.append(
        f"{m.samples} setpoints over {m.duration_s:.2f} s at {m.setpoint_rate_hz:.2f} Hz; guard: "
        f"{s.get('clamped', 0)} clamped, {s.get('breaches', 0)} breaches; "
        f"simulated {result.steps} ticks in {result.sim_wall_s:.2f} s"
    )
    if result.guard_max_shift_m > result.max_deviation_m:
        lines.append(
            f"note: the guard's speed/acceleration shaping moved setpoints up to "
            f"{result.guard_max_shift_m * 1e3:.1f} mm "
            f"from the trajectory (limits.max_deviation {result.max_deviation_m * 1e3:.1f} mm); scores are against "
            f"the unshaped trajectory"
        )
    if refusal is not None:  # what `hil check` (and so `hil fly`) judges, not this run's guard
        lines.append(f"note: `hil check` refuses this trial for a flight with this profile: {refusal}")
    return "\n".join(lines)


def envelope_check(traj: Trajectory, profile: LabProfile) -> Any:
    """Return `safety.envelope.check` of ``traj`` for the profile's vehicle (the check `hil check` and `fly` run)."""

    params = vehicle_params(profile)
    envelope = VehicleEnvelope(mass=params.mass, max_thrust=params.max_thrust, max_tilt_deg=params.max_tilt_deg,
                               g=params.g, name="Crazyflie 2.x", min_thrust=4.0 * params.thrust_min)
    return check(traj, profile, envelope)


def _f(v: float | None, scale: float = 1.0) -> str:
    return "n/a" if v is None else f"{v * scale:.3f}"
