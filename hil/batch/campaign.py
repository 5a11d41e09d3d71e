"""A campaign: trials x controllers flown in-process, in parallel, scored in the paper's tables.

Writes into the campaign directory:

    mse.md        paper Table II layout: one column per trial, rows "x <controller>" then
                  "z <controller>", MSE in units of 1e-3 m^2, 3 decimals
    dtw.md        paper Table III layout: DTW minimum-path distance in m, 3 decimals
    summary.csv   one row per run (scores, guard counts, status, run directory)
    summary.png   every trial x controller drawn (hil.rundir.summary_plot); not with ``plots=False``
    <trial>-<controller>[-ff]/   one run directory per trial and controller
    plots/<trial>.png   reference and every controller's response per axis (paper Fig. 3);
                  not with ``plots=False`` (`--no-plots`: tables only, the runs' figures skipped too)

Runs go to an executor (``hil.batch.executor``): local worker processes (``--jobs``,
default the cores), forked once after the parent loaded the pipeline and the
controllers' compiled kernels, or the workers of a Dask scheduler; longest
trial first so the workers drain evenly. A Dask worker cannot write to this
machine's disk, so there each run is written to a scratch directory and its
files come back with the result (``RunResult.files``). A failed run is
reported, marked in the tables and summary.csv, and makes the campaign exit
non-zero; the other runs still finish.
"""

from __future__ import annotations

import csv
import dataclasses
import gc
import io
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO

from firmware_model.options import Controller
from hil.batch import simulate
from hil.batch.executor import DaskExecutor, Executor, default_jobs, open_executor
from hil.inputs.gains import GainsFile
from hil.replay.plan import RunMode
from hil.rundir.directory import FLIGHT_CSV, read_flight_csv, write_atomic
from hil.rundir.plots import plot_comparison
from hil.rundir.summary_plot import plot_summary
from hil.scoring.dtw import warm_up as dtw_warm_up
from hil.scoring.metrics import Flight
from safety.profile import load_profile
from trajectories import load_trajectory
from trajectories.errors import FlightAborted, InputError, KickflightError, parse_choice
from trajectories.files import prepare_output_dir

__all__ = ["CampaignResult", "RunResult", "Task", "default_jobs", "execute", "plan", "raise_if_failed", "run_campaign",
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
class RunResult:
    """What a run sends back: its summary row, or the error that stopped it."""

    task: Task
    row: dict[str, Any] = field(default_factory=dict)  # SUMMARY_COLUMNS values; empty when failed
    error: str | None = None  # one-line reason when failed
    files: tuple[tuple[str, bytes], ...] = ()  # (path relative to the run directory, content) if collected


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign."""

    directory: Path
    runs: tuple[RunResult, ...]  # in table order (trial, controller)
    wall_s: float  # s, whole campaign
    mse_md: str  # text of mse.md
    dtw_md: str  # text of dtw.md
    plot_errors: tuple[str, ...] = ()  # comparison figures that could not be drawn
    executor: str = "local"  # where the runs went

    @property
    def failures(self) -> tuple[RunResult, ...]:
        """Return the runs that failed."""
        return tuple(o for o in self.runs if o.error is not None)


def _collect(directory: Path) -> tuple[tuple[str, bytes], ...]:
    return tuple((str(p.relative_to(directory)), p.read_bytes()) for p in sorted(directory.rglob("*")) if p.is_file())


def run_task(task: Task) -> RunResult:
    """Fly one task and return its RunResult; never raises (a failure is a RunResult with an error)."""

    scratch = tempfile.mkdtemp(prefix="kickflight-run-") if task.collect_files else None
    try:
        spec = simulate.prepare(task.spec, task.controller, task.feedforward, task.profile_path, gains=task.gains)
        res = simulate.run(spec, scratch or task.out_dir, plots=task.plots)
        files = _collect(Path(scratch)) if scratch else ()
    except KickflightError as exc:
        return RunResult(task, error=str(exc))
    except Exception as exc:  # a bug must not take the other runs down; it is reported and fails the campaign
        return RunResult(task, error=f"internal error: {type(exc).__name__}: {exc}")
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
    return RunResult(task, row=row, files=files)


def plan(specs: Sequence[str], controllers: Sequence[str], feedforward: bool, profile_path: str | None,
         out_dir: Path, gains: GainsFile | None = None, plots: bool = True) -> list[Task]:
    """Return the campaign's tasks in table order, after validating every input (InputError before any run)."""
    if not controllers:
        raise InputError("--controllers: empty list")
    controllers = [parse_choice(Controller, c, "--controllers", "controller") for c in controllers]
    if len(set(controllers)) != len(controllers):
        raise InputError(f"--controllers: a controller is listed twice in {','.join(controllers)}")
    if not specs:
        raise InputError("TRAJ: no trajectories to fly")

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
        for s, t in zip(specs, trajs, strict=True) for c in controllers
    ]


def warm_up(controllers: Sequence[str], plots: bool = True) -> None:
    """Import the pipeline and load each controller's compiled kernel in this process (before forking workers)."""
    if plots:
        import matplotlib  # lazy: matplotlib (~2.6 s to import), only when this runs

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot  # noqa: F401

        import hil.rundir.plots  # noqa: F401
    import firmware_model.crazyflie.simulator  # noqa: F401
    import hil.replay.tracking  # noqa: F401
    import hil.rundir.params  # noqa: F401  (and the rest of a run's imports: not once per worker after the fork)
    import hil.rundir.report  # noqa: F401
    import safety.guard  # noqa: F401
    import safety.placement  # noqa: F401
    import trajectories.smoothing  # noqa: F401

    simulate.warm_up(list(controllers))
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


def _write_files(run: RunResult) -> None:
    base = Path(run.task.out_dir)
    for rel, data in run.files:
        path = base / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_bytes(data)
        os.replace(tmp, path)


def execute(tasks: Sequence[Task], executor: Executor, progress: CampaignProgress | None = None,
            plots_dir: Path | None = None) -> tuple[list[RunResult], list[str]]:
    """Run ``tasks`` on ``executor``; return runs in task order and the comparison figures' errors.

    With ``plots_dir``, each trial whose runs all succeeded also gets its
    comparison figure ``plots_dir/<trial>.png``, drawn on the executor too.
    """
    if not executor.shares_filesystem:
        tasks = [dataclasses.replace(t, collect_files=True) for t in tasks]
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i].duration_s)

    def done(k: int, result: Any) -> None:
        i = order[k]
        o = result if isinstance(result, RunResult) else RunResult(tasks[i],
                                                                   error=getattr(result, "message", str(result)))
        if o.files:
            _write_files(o)
        if progress:
            progress.update(o)
        runs[i] = RunResult(o.task, o.row, o.error)  # the files are on disk now: do not keep them in memory

    runs: dict[int, RunResult] = {}
    executor.map(run_task, [tasks[i] for i in order], chunk=1, on_result=done)
    result = [runs[i] for i in range(len(tasks))]
    errors: list[str] = []
    if plots_dir is not None:
        plots_dir.mkdir(parents=True, exist_ok=True)
        jobs = comparison_jobs(result, plots_dir)
        for job, drawn in zip(jobs, executor.map(compare_trial, jobs), strict=True):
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
        runs, plot_errors = execute(tasks, ex, CampaignProgress(len(tasks), progress_stream),
                                        plots_dir=out / "plots" if plots else None)
        name = ex.name
    for err in plot_errors:
        (progress_stream or sys.stderr).write(f"campaign: FAILED: {err}\n")
    mse_md, dtw_md = tables(runs, RunMode.of(feedforward))
    write_atomic(out / "mse.md", mse_md)
    write_atomic(out / "dtw.md", dtw_md)
    write_atomic(out / "summary.csv", summary_csv(runs))
    if runs and plots:

        plot_summary(out / "summary.csv", out / "summary.png")
    return CampaignResult(directory=out, runs=tuple(runs), wall_s=time.perf_counter() - start,
                          mse_md=mse_md, dtw_md=dtw_md, plot_errors=tuple(plot_errors), executor=name)


def raise_if_failed(result: CampaignResult) -> None:
    """Raise FlightAborted naming the failed runs' count when any run (or comparison figure) failed."""
    f = result.failures
    if not f and result.plot_errors:
        raise FlightAborted(f"campaign: {len(result.plot_errors)} comparison figure(s) failed: {result.plot_errors[0]}")
    if f:
        first = f[0]
        raise FlightAborted(
            f"campaign: {len(f)} of {len(result.runs)} runs failed (first: {first.task.trajectory_id} "
            f"{first.task.controller}: {first.error}); see {result.directory / 'summary.csv'}"
        )


# -- A campaign's progress line and its per-trial comparison figures (plots/<trial>.png, paper Fig. 3)
class CampaignProgress:
    """A progress bar on a terminal, a plain line per finished run otherwise."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def update(self, run: RunResult) -> None:
        """Account for one finished run and redraw."""
        self.done += 1
        task = run.task
        el = time.perf_counter() - self.start
        if run.error is not None:
            self.failed += 1
            what = f"FAILED: {run.error}"
        else:
            r = run.row
            what = f"ok  mse x {r['mse_x'] * 1e3:.3f} z {r['mse_z'] * 1e3:.3f} (1e-3 m^2)"
        name = f"{task.trajectory_id} {task.controller}"
        if self.tty:
            width = 28
            fill = int(width * self.done / self.total)
            bar = "#" * fill + "-" * (width - fill)
            fails = f" {self.failed} failed" if self.failed else ""
            self.stream.write(f"\r\x1b[2K[{bar}] {self.done}/{self.total} {el:5.1f} s{fails}  {name}")
            if run.error is not None:
                self.stream.write(f"\n{name}: {what}\n")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"campaign: {self.done}/{self.total} {name} {what} [{el:.1f} s]\n")
        self.stream.flush()


@dataclass(frozen=True, eq=False)
class CompareJob:
    """One trial's comparison figure: every controller's response over the reference (paper Fig. 3).

    Carries the flights themselves (not run directories), so any worker, on
    any machine, can draw it; ``compare_trial`` returns the PNG's bytes.
    """

    trajectory_id: str
    mode: str
    runs: tuple[tuple[str, Flight, dict], ...]  # (controller, its flight, {"x": mse, "z": mse})
    path: str  # the PNG the caller writes


def compare_trial(job: CompareJob) -> tuple[str | None, bytes]:
    """Draw one comparison figure; return (None, PNG bytes), or (the one-line reason it failed, b"")."""
    try:
        with tempfile.TemporaryDirectory(prefix="kickflight-compare-") as tmp:
            png = Path(tmp) / "compare.png"
            plot_comparison(job.trajectory_id, job.mode, {c: f for c, f, _ in job.runs},
                            {c: m for c, _, m in job.runs}, png)
            return None, png.read_bytes()
    except Exception as exc:  # reported, and fails the campaign, like a failed run
        return f"comparison plot {job.path}: {type(exc).__name__}: {exc}", b""


def comparison_jobs(runs: Sequence[RunResult], plots_dir: Path) -> list[CompareJob]:
    """Return one CompareJob per trial whose runs all succeeded (controllers in table order)."""
    by_trial: dict[str, list[RunResult]] = {}
    for o in runs:
        by_trial.setdefault(o.task.trajectory_id, []).append(o)
    jobs = []
    for trial, trial_runs in by_trial.items():
        if any(r.error is not None for r in trial_runs):
            continue
        jobs.append(CompareJob(
            trajectory_id=trial, mode=trial_runs[0].row["mode"],
            runs=tuple((r.task.controller, read_flight_csv(Path(r.task.out_dir) / FLIGHT_CSV),
                        {"x": r.row["mse_x"], "z": r.row["mse_z"]}) for r in trial_runs),
            path=str(plots_dir / f"{trial}.png")))
    return jobs



# -- The campaign's outputs as text: mse.md and dtw.md (the paper's Tables II and III layout) and summary.csv.
SUMMARY_COLUMNS = ("trajectory", "controller", "mode", "mse_x", "mse_z", "dtw_x", "dtw_z", "lag_x_s", "lag_z_s",
                   "samples", "duration_s", "clamped", "breaches", "guard_max_shift_mm", "sim_wall_s", "status",
                    "run_dir")


def _table(runs: Sequence[RunResult], metric: str, scale: float, title: str) -> str:
    trials: list[str] = []
    controllers: list[str] = []
    cell: dict[tuple[str, str], RunResult] = {}
    for o in runs:
        t, c = o.task.trajectory_id, o.task.controller
        if t not in trials:
            trials.append(t)
        if c not in controllers:
            controllers.append(c)
        cell[(t, c)] = o
    lines = [title, "", "| | " + " | ".join(trials) + " |", "|---|" + "---:|" * len(trials)]
    for axis in ("x", "z"):
        for c in controllers:
            vals = []
            for t in trials:
                got = cell.get((t, c))
                v = None if got is None or got.error is not None else got.row.get(f"{metric}_{axis}")
                if got is not None and got.error is not None:
                    vals.append("failed")
                else:
                    vals.append("n/a" if v is None else f"{v * scale:.3f}")
            lines.append(f"| {axis} {c} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _shaping_note(runs: Sequence[RunResult]) -> str:
    # The guard's speed/acceleration shaping can move setpoints away from the
    # ankle path; where it moved them further than the profile's
    # max_deviation (which `hil check` refuses for a flight), say so, since the
    # scores are against the unshaped path.
    worst: dict[str, float] = {}
    limit = None
    for o in runs:
        if o.error is None and o.row["guard_max_shift_mm"] > o.row["max_deviation_mm"]:
            t = o.task.trajectory_id
            worst[t] = max(worst.get(t, 0.0), o.row["guard_max_shift_mm"])
            limit = o.row["max_deviation_mm"]
    if not worst:
        return ""
    listed = ", ".join(f"{t} ({mm:.1f} mm)" for t, mm in worst.items())
    return (f"\nThe safety guard's speed/acceleration shaping moved setpoints more than limits.max_deviation "
            f"({limit:.1f} mm) in: {listed}; scores are against the unshaped trajectory.\n")


def tables(runs: Sequence[RunResult], mode: str) -> tuple[str, str]:
    """Return the text of mse.md and dtw.md (paper Tables II and III layout)."""
    where = f"in-process simulation, {mode} mode"
    note = _shaping_note(runs)
    mse_md = _table(runs, "mse", 1e3, f"Mean squared error (all values in 1e-3 m^2), {where}") + note
    dtw_md = _table(runs, "dtw", 1.0, f"Dynamic Time Warping minimum path distance (m), {where}") + note
    return mse_md, dtw_md


def summary_csv(runs: Sequence[RunResult]) -> str:
    """Return summary.csv: one row per run (scores, guard counts, status, run directory)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for o in runs:
        if o.error is None:
            w.writerow(["" if o.row[k] is None else (f"{o.row[k]:.9g}" if isinstance(o.row[k], float) else o.row[k])
                        for k in SUMMARY_COLUMNS])
        else:
            t = o.task
            row = {k: "" for k in SUMMARY_COLUMNS}
            row.update(trajectory=t.trajectory_id, controller=t.controller,
                       mode=RunMode.of(t.feedforward),
                       status="failed: " + o.error, run_dir=t.out_dir)
            w.writerow([row[k] for k in SUMMARY_COLUMNS])
    return buf.getvalue()
