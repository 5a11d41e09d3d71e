"""A campaign: trials x controllers flown in-process, in parallel, scored in the paper's tables.

Writes into the campaign directory:

    mse.md        paper Table II layout: one column per trial, rows "x <controller>" then
                  "z <controller>", MSE in units of 1e-3 m^2, 3 decimals
    dtw.md        paper Table III layout: DTW minimum-path distance in m, 3 decimals
    summary.csv   one row per run (scores, guard counts, status, run directory)
    summary.png   every trial x controller drawn (hil.summary_plot); not with ``plots=False``
    <trial>-<controller>[-ff]/   one run directory per trial and controller
    plots/<trial>.png   reference and every controller's response per axis (paper Fig. 3);
                  not with ``plots=False`` (`--no-plots`: tables only, the runs' figures skipped too)

Runs go to an executor (``hil.executor``): local worker processes (``--jobs``,
default the cores), forked once after the parent loaded the pipeline and the
controllers' compiled kernels, or the workers of a Dask scheduler; longest
trial first so the workers drain evenly. A Dask worker cannot write to this
machine's disk, so there each run is written to a scratch directory and its
files come back with the result (``Outcome.files``). A failed run is
reported, marked in the tables and summary.csv, and makes the campaign exit
non-zero; the other runs still finish.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO

from firmware_model.options import Controller
from hil import campaign_output as output
from hil.campaign_tables import SUMMARY_COLUMNS, summary_csv, tables
from hil.executor import DaskExecutor, Executor, default_jobs, open_executor
from hil.gains_file import GainsFile
from hil.plan import RunMode
from hil.rundir import write_atomic
from trajectories.errors import FlightAborted, InputError, KickflightError, parse_choice
from trajectories.files import prepare_output_dir
__all__ = ["CampaignResult", "Outcome", "Task", "default_jobs", "execute", "plan", "raise_if_failed", "run_campaign",
           "run_task"]


@dataclass(frozen=True)
class Task:
    """One run of a campaign (picklable: it crosses into a worker process)."""

    spec: str  # trajectory spec as given (bundled id or path)
    trajectory_id: str
    duration_s: float  # s, for longest-first scheduling
    controller: str
    feedforward: bool
    profile_path: str | None
    out_dir: str  # this run's directory
    gains: tuple[tuple[str, float], ...] = ()  # controller gain overrides (from --gains)
    plots: bool = True  # the run's own figures
    collect_files: bool = False  # write to a scratch directory and return the files (remote workers)


@dataclass(frozen=True)
class Outcome:
    """What a run sends back: its summary row, or the error that stopped it."""

    task: Task
    row: dict[str, Any] = field(default_factory=dict)  # SUMMARY_COLUMNS values; empty when failed
    error: str | None = None  # one-line reason when failed
    files: tuple[tuple[str, bytes], ...] = ()  # (path relative to the run directory, content) if collected


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign."""

    directory: Path
    outcomes: tuple[Outcome, ...]  # in table order (trial, controller)
    wall_s: float  # s, whole campaign
    mse_md: str  # text of mse.md
    dtw_md: str  # text of dtw.md
    plot_errors: tuple[str, ...] = ()  # comparison figures that could not be drawn
    executor: str = "local"  # where the runs went

    @property
    def failures(self) -> tuple[Outcome, ...]:
        """Return the runs that failed."""
        return tuple(o for o in self.outcomes if o.error is not None)


def _collect(directory: Path) -> tuple[tuple[str, bytes], ...]:
    return tuple((str(p.relative_to(directory)), p.read_bytes()) for p in sorted(directory.rglob("*")) if p.is_file())


def run_task(task: Task) -> Outcome:
    """Fly one task and return its Outcome; never raises (a failure is an Outcome with an error)."""
    from hil import simulate

    scratch = tempfile.mkdtemp(prefix="kickflight-run-") if task.collect_files else None
    try:
        spec = simulate.prepare(task.spec, task.controller, task.feedforward, task.profile_path, gains=task.gains)
        res = simulate.run(spec, scratch or task.out_dir, plots=task.plots)
        files = _collect(Path(scratch)) if scratch else ()
    except KickflightError as exc:
        return Outcome(task, error=str(exc))
    except Exception as exc:  # a bug must not take the other runs down; it is reported and fails the campaign
        return Outcome(task, error=f"internal error: {type(exc).__name__}: {exc}")
    finally:
        if scratch:
            shutil.rmtree(scratch, ignore_errors=True)
    m = res.metrics
    row = {
        "trajectory": m.trajectory, "controller": m.controller, "mode": m.mode,
        "mse_x": m.mse["x"], "mse_z": m.mse["z"], "dtw_x": m.dtw["x"], "dtw_z": m.dtw["z"],
        "lag_x_s": m.lag_s["x"], "lag_z_s": m.lag_s["z"], "samples": m.samples, "duration_s": m.duration_s,
        "clamped": m.safety.get("clamped", 0), "breaches": m.safety.get("breaches", 0),
        "guard_max_shift_mm": res.guard_max_shift_m * 1e3, "sim_wall_s": res.sim_wall_s,
        "status": "ok", "run_dir": task.out_dir,
        "max_deviation_mm": res.max_deviation_m * 1e3,  # not a summary column: for the tables' note
    }
    return Outcome(task, row=row, files=files)


def plan(specs: Sequence[str], controllers: Sequence[str], feedforward: bool, profile_path: str | None,
         out_dir: Path, gains: GainsFile | None = None, plots: bool = True) -> list[Task]:
    """Return the campaign's tasks in table order, after validating every input (InputError before any run)."""
    from hil import simulate
    from trajectories import load_trajectory

    if not controllers:
        raise InputError("--controllers: empty list")
    controllers = [parse_choice(Controller, c, "--controllers", "controller") for c in controllers]
    if len(set(controllers)) != len(controllers):
        raise InputError(f"--controllers: a controller is listed twice in {','.join(controllers)}")
    if not specs:
        raise InputError("TRAJ: no trajectories to fly")
    from safety.profile import load_profile

    simulate.vehicle_params(load_profile(profile_path))  # profile and [vehicle] errors before any run
    simulate.estimate_model(load_profile(profile_path))  # and [estimate] ones
    trajs = [load_trajectory(s) for s in specs]
    ids = [t.id for t in trajs]
    dup = {i for i in ids if ids.count(i) > 1}
    if dup:
        raise InputError(f"TRAJ: trajectory id {sorted(dup)[0]!r} given twice (run directories would collide)")
    suffix = "-ff" if feedforward else ""
    return [
        Task(spec=s, trajectory_id=t.id, duration_s=t.duration, controller=c, feedforward=feedforward,
             profile_path=profile_path, out_dir=str(out_dir / f"{t.id}-{c}{suffix}"),
             gains=gains.for_controller(c) if gains else (), plots=plots)
        for s, t in zip(specs, trajs) for c in controllers
    ]


def warm_up(controllers: Sequence[str], plots: bool = True) -> None:
    """Import the pipeline and load each controller's compiled kernel in this process (before forking workers)."""
    if plots:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot  # noqa: F401

        import hil.plots  # noqa: F401
    import firmware_model.crazyflie.simulator  # noqa: F401
    import hil.params_record  # noqa: F401  (and the rest of a run's imports: not once per worker after the fork)
    import hil.report  # noqa: F401
    import hil.simulate
    import hil.tracking  # noqa: F401
    import safety.guard  # noqa: F401
    import safety.placement  # noqa: F401
    import trajectories.smoothing  # noqa: F401
    from hil.dtw import warm_up as dtw_warm_up

    hil.simulate.warm_up(list(controllers))
    dtw_warm_up()  # every run scores four DTW distances
    # Keep the warmed objects (the pipeline, numba's ~1e6 objects) out of the collector's reach: the workers'
    # collections then do not touch (and so copy) the pages they share, and no later collection scans them
    # again, the interpreter's final ones included (0.3 s at exit when they were unfrozen). They live as long
    # as the process anyway. The collector, off while they were made (`hil campaign`), runs again.
    gc.freeze()
    gc.enable()


@dataclass(frozen=True)
class _Warm:
    """A picklable warm-up for an executor (Dask runs it on every worker)."""

    controllers: tuple[str, ...]
    plots: bool

    def __call__(self) -> None:
        warm_up(self.controllers, self.plots)


def _write_files(outcome: Outcome) -> None:
    base = Path(outcome.task.out_dir)
    for rel, data in outcome.files:
        path = base / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)


def execute(tasks: Sequence[Task], executor: Executor, progress: output.Progress | None = None,
            plots_dir: Path | None = None) -> tuple[list[Outcome], list[str]]:
    """Run ``tasks`` on ``executor``; return outcomes in task order and the comparison figures' errors.

    With ``plots_dir``, each trial whose runs all succeeded also gets its
    comparison figure ``plots_dir/<trial>.png``, drawn on the executor too.
    """
    if not executor.shares_filesystem:
        tasks = [dataclasses.replace(t, collect_files=True) for t in tasks]
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i].duration_s)

    def done(k: int, result: Any) -> None:
        i = order[k]
        o = result if isinstance(result, Outcome) else Outcome(tasks[i], error=getattr(result, "message", str(result)))
        if o.files:
            _write_files(o)
        if progress:
            progress.update(o)
        outcomes[i] = Outcome(o.task, o.row, o.error)  # the files are on disk now: do not keep them in memory

    outcomes: dict[int, Outcome] = {}
    executor.map(run_task, [tasks[i] for i in order], chunk=1, on_result=done)
    result = [outcomes[i] for i in range(len(tasks))]
    errors: list[str] = []
    if plots_dir is not None:
        plots_dir.mkdir(parents=True, exist_ok=True)
        jobs = output.comparison_jobs(result, plots_dir)
        for job, drawn in zip(jobs, executor.map(output.compare_trial, jobs)):
            err, png = drawn if isinstance(drawn, tuple) else (drawn.message, b"")
            if err:
                errors.append(err)
            else:
                Path(job.path).write_bytes(png)
    return result, errors


def run_campaign(specs: Sequence[str], controllers: Sequence[str], feedforward: bool, jobs: int, out_dir: str | Path,
                 profile_path: str | None = None, progress_stream: TextIO | None = None, plots: bool = True,
                 executor: str | None = None, gains: GainsFile | None = None) -> CampaignResult:
    """Run every trial x controller, write mse.md, dtw.md, summary.csv and the run directories; return the result.

    ``executor``: None or "local" (``jobs`` processes), or "dask://HOST:PORT".
    ``plots=False``: tables only (no figures, neither per run nor per trial).
    """
    out = Path(out_dir)
    tasks = plan(specs, controllers, feedforward, profile_path, out, gains=gains, plots=plots)
    prepare_output_dir(out, "--out", "campaign directory")  # exists, or made, and writable: else exit 2
    start = time.perf_counter()
    warm = _Warm(tuple(sorted({t.controller for t in tasks})), plots)
    with open_executor(executor, min(jobs, len(tasks)), warm) as ex:
        if isinstance(ex, DaskExecutor):
            # the runs warm up on the workers, not here (warm_up freezes before forking local ones): what this
            # process loaded (the pipeline, distributed's client) lives as long, and the collector runs again
            gc.freeze()
            gc.enable()
        outcomes, plot_errors = execute(tasks, ex, output.Progress(len(tasks), progress_stream),
                                        plots_dir=out / "plots" if plots else None)
        name = ex.name
    for err in plot_errors:
        (progress_stream or sys.stderr).write(f"campaign: FAILED: {err}\n")
    mse_md, dtw_md = tables(outcomes, RunMode.of(feedforward))
    write_atomic(out / "mse.md", mse_md)
    write_atomic(out / "dtw.md", dtw_md)
    write_atomic(out / "summary.csv", summary_csv(outcomes))
    if outcomes and plots:
        from hil.summary_plot import plot_summary

        plot_summary(out / "summary.csv", out / "summary.png")
    return CampaignResult(directory=out, outcomes=tuple(outcomes), wall_s=time.perf_counter() - start,
                          mse_md=mse_md, dtw_md=dtw_md, plot_errors=tuple(plot_errors), executor=name)


def raise_if_failed(result: CampaignResult) -> None:
    """Raise FlightAborted naming the failed runs' count when any run (or comparison figure) failed."""
    f = result.failures
    if not f and result.plot_errors:
        raise FlightAborted(f"campaign: {len(result.plot_errors)} comparison figure(s) failed: {result.plot_errors[0]}")
    if f:
        first = f[0]
        raise FlightAborted(
            f"campaign: {len(f)} of {len(result.outcomes)} runs failed (first: {first.task.trajectory_id} "
            f"{first.task.controller}: {first.error}); see {result.directory / 'summary.csv'}"
        )
