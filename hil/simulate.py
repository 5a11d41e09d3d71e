"""One in-process run: the setpoint pipeline (``hil.plan``) -> simulate_track -> run directory.

This is the paper's simulation pipeline without MAVLink (`hil simulate`, and
each run of `hil campaign`). Setpoints change at the trajectory's frame rate
and are held between frames, as the paper streamed them; the guard stands
between every setpoint and the simulator, as it does in `hil fly`.

- position mode: setpoint k = the placed ankle position of frame k (raw, as
  the paper sent the digitized positions).
- feedforward mode: the same positions plus the smoothed ankle velocity and
  acceleration (``trajectories.smoothing``), used by mellinger and lee and
  ignored by pid, like the firmware.

metrics.json of an in-process run: ``vehicle`` "in-process",
``setpoint_rate_hz`` the trajectory's fps, ``send_jitter_ms`` null values
(nothing is sent: each setpoint is applied exactly at its physics tick).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.rundir import Metrics, RunWriter
from safety.profile import LabProfile
from firmware_model.options import Controller
from hil.plan import RunMode
from trajectories.errors import parse_choice
from trajectories.trajectory import Trajectory

VEHICLE = "in-process"


@dataclass(frozen=True)
class RunSpec:
    """What one in-process run flies; every field already validated by `prepare`."""

    trajectory: Trajectory
    controller: Controller
    feedforward: bool
    profile: LabProfile
    gains: tuple[tuple[str, float], ...] = ()  # controller gain overrides (Simulator.set_gain names), from --gains

    @property
    def mode(self) -> RunMode:
        """Return the metrics.json mode."""
        return RunMode.of(self.feedforward)


@dataclass(frozen=True)
class RunResult:
    """A finished in-process run."""

    directory: Path
    metrics: Metrics
    sim_wall_s: float  # s, wall time of simulate_track alone
    steps: int  # physics ticks simulated (1 kHz), settling included
    guard_max_shift_m: float  # m, farthest the guard moved a setpoint from the placed trajectory
    max_deviation_m: float  # m, the profile's limits.max_deviation (what `hil check` allows)


def prepare(spec: str, controller: str, feedforward: bool, profile_path: str | None,
            gains: tuple[tuple[str, float], ...] = ()) -> RunSpec:
    """Return a validated RunSpec: trajectory loaded, controller known, profile and [vehicle] overrides valid."""
    from safety.profile import load_profile
    from trajectories import load_trajectory

    traj = load_trajectory(spec)
    chosen = parse_choice(Controller, controller, "--controller", "controller")
    profile = load_profile(profile_path)
    vehicle_params(profile)  # [vehicle] errors surface before anything runs
    estimate_model(profile)  # and [estimate] ones
    return RunSpec(trajectory=traj, controller=chosen, feedforward=feedforward, profile=profile, gains=tuple(gains))


def vehicle_params(profile: LabProfile):
    """Return the Crazyflie parameters with the profile's [vehicle] overrides (InputError naming the key)."""
    from firmware_model.crazyflie.params import crazyflie2

    return crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")


def estimate_model(profile: LabProfile):
    """Return the estimate/delay model of the profile's [estimate] table (InputError naming the key)."""
    from firmware_model.crazyflie.estimate import EstimateModel

    return EstimateModel.from_mapping(profile.estimate, where=f"{profile.source}: [estimate]")


def warm_up(controller_names: tuple[str, ...] | list[str]) -> None:
    """Load (or compile) the simulator kernel of each controller now, with a two-setpoint run.

    A campaign calls this before forking its workers, so they inherit the
    compiled code instead of each loading it from numba's cache again.
    """
    from firmware_model.crazyflie.params import crazyflie2
    from firmware_model.crazyflie.simulator import simulate_track

    t = np.array([0.0, 0.01])
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    for name in controller_names:
        simulate_track(crazyflie2(), name, t, pos, settle_s=0.0)


def run(spec: RunSpec, out_dir: str | Path, plots: bool = True) -> RunResult:
    """Fly ``spec`` in-process and write its run directory to ``out_dir``; return the result.

    Raises SafetyRefusal when the guard refuses a setpoint (non-finite values),
    FlightAborted when the simulated vehicle diverges (``simulate_track`` checks every tick).
    """
    from firmware_model.crazyflie.simulator import simulate_track
    from hil.plan import build_plan, guarded_path

    traj = spec.trajectory
    plan = build_plan(traj, spec.profile, spec.feedforward)
    guarded = guarded_path(plan, spec.profile)
    t0 = time.perf_counter()
    track = simulate_track(vehicle_params(spec.profile), spec.controller, guarded.t, guarded.pos,
                           vel=guarded.vel, acc=guarded.acc, estimate=estimate_model(spec.profile),
                           gains=dict(spec.gains))
    sim_wall = time.perf_counter() - t0
    writer = RunWriter(out_dir, trajectory=traj, controller=spec.controller, mode=spec.mode, vehicle=VEHICLE)
    from hil.params_record import simulate_record, write_params
    from hil.rundir import fence_record

    write_params(writer.directory, simulate_record(vehicle_params(spec.profile), spec.controller))
    with writer:
        # ref is the placed ankle path (what the infant did), not the guard's shaped copy.
        writer.add_many(plan.t, plan.ref, track.pos)
        stats = guarded.stats
        metrics = writer.finish(
            {
                "setpoint_rate_hz": float(traj.fps),
                "fence": fence_record(spec.profile),
                "safety": {"clamped": int(stats.clamped), "breaches": int(stats.breaches), "failsafe": None},
            },
            plots=plots,
        )
    return RunResult(directory=writer.directory, metrics=metrics, sim_wall_s=sim_wall, steps=int(track.steps),
                     guard_max_shift_m=float(stats.max_shift_m), max_deviation_m=spec.profile.limits.max_deviation)


def summary_table(result: RunResult) -> str:
    """Return a short plain-text table of a run's scores (for the terminal)."""
    m = result.metrics
    lines = [
        f"{m.trajectory} {m.controller} ({m.mode}, {m.vehicle})",
        f"{'axis':<5} {'MSE [1e-3 m^2]':>15} {'DTW [m]':>9} {'lag [s]':>8}",
    ]
    for a in ("x", "z"):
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
            f"note: the guard's speed/acceleration shaping moved setpoints up to {result.guard_max_shift_m * 1e3:.1f} mm "
            f"from the trajectory (limits.max_deviation {result.max_deviation_m * 1e3:.1f} mm): "
            f"`hil check` refuses this trial for a flight with this profile; scores are against the unshaped trajectory"
        )
    return "\n".join(lines)


def _f(v: float | None, scale: float = 1.0) -> str:
    return "n/a" if v is None else f"{v * scale:.3f}"
