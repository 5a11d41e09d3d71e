"""A campaign: trials x controllers flown in-process, in parallel, scored in the paper's tables.

Writes into the campaign directory:

    mse.md        paper Table II layout: one column per trial, rows "x <controller>" then
                  "z <controller>", MSE in units of 1e-3 m^2, 3 decimals
    dtw.md        paper Table III layout: DTW minimum-path distance in m, 3 decimals
    summary.csv   one row per run (scores, guard counts, status, run directory)
    summary.png   every trial x controller drawn (hil.summary_plot)
    <trial>-<controller>[-ff]/   one run directory per trial and controller
    plots/<trial>.png   reference and every controller's response per axis (paper Fig. 3)

Runs go to a process pool (``--jobs``, default: the number of cores),
longest trial first so the pool drains evenly. Workers are forked after the
parent has imported the pipeline and loaded the controllers' compiled
kernels, so each does not pay that again. A failed run is reported, marked in the
tables and summary.csv, and makes the campaign exit non-zero; the other runs
still finish.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, TextIO

from hil.campaign_tables import summary_csv, tables
from hil.plan import RunMode
from hil.rundir import write_atomic
from firmware_model.options import Controller
from trajectories.errors import FlightAborted, InputError, KickflightError, parse_choice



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


@dataclass(frozen=True)
class Outcome:
    """What a run sends back: its summary row, or the error that stopped it."""

    task: Task
    row: dict[str, Any] = field(default_factory=dict)  # SUMMARY_COLUMNS values; empty when failed
    error: str | None = None  # one-line reason when failed


@dataclass(frozen=True)
class CampaignResult:
    """A finished campaign."""

    directory: Path
    outcomes: tuple[Outcome, ...]  # in table order (trial, controller)
    wall_s: float  # s, whole campaign
    mse_md: str  # text of mse.md
    dtw_md: str  # text of dtw.md
    plot_errors: tuple[str, ...] = ()  # comparison figures that could not be drawn

    @property
    def failures(self) -> tuple[Outcome, ...]:
        """Return the runs that failed."""
        return tuple(o for o in self.outcomes if o.error is not None)


def run_task(task: Task) -> Outcome:
    """Fly one task and return its Outcome; never raises (a failure is an Outcome with an error)."""
    from hil import simulate

    try:
        spec = simulate.prepare(task.spec, task.controller, task.feedforward, task.profile_path)
        res = simulate.run(spec, task.out_dir)
    except KickflightError as exc:
        return Outcome(task, error=str(exc))
    except Exception as exc:  # a bug must not take the other runs down; it is reported and fails the campaign
        return Outcome(task, error=f"internal error: {type(exc).__name__}: {exc}")
    m = res.metrics
    row = {
        "trajectory": m.trajectory, "controller": m.controller, "mode": m.mode,
        "mse_x": m.mse["x"], "mse_z": m.mse["z"], "dtw_x": m.dtw["x"], "dtw_z": m.dtw["z"],
        "lag_x_s": m.lag_s["x"], "lag_z_s": m.lag_s["z"], "samples": m.samples, "duration_s": m.duration_s,
        "clamped": m.safety.get("clamped", 0), "breaches": m.safety.get("breaches", 0),
        "guard_max_shift_mm": res.guard_max_shift_m * 1e3, "sim_wall_s": res.sim_wall_s,
        "status": "ok", "run_dir": str(res.directory),
        "max_deviation_mm": res.max_deviation_m * 1e3,  # not a summary column: for the tables' note
    }
    return Outcome(task, row=row)


def plan(specs: Sequence[str], controllers: Sequence[str], feedforward: bool, profile_path: str | None,
         out_dir: Path) -> list[Task]:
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
             profile_path=profile_path, out_dir=str(out_dir / f"{t.id}-{c}{suffix}"))
        for s, t in zip(specs, trajs) for c in controllers
    ]


class Progress:
    """A progress bar on a terminal, a plain line per finished run otherwise."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def update(self, outcome: Outcome) -> None:
        """Account for one finished run and redraw."""
        self.done += 1
        task = outcome.task
        el = time.perf_counter() - self.start
        if outcome.error is not None:
            self.failed += 1
            what = f"FAILED: {outcome.error}"
        else:
            r = outcome.row
            what = f"ok  mse x {r['mse_x'] * 1e3:.3f} z {r['mse_z'] * 1e3:.3f} (1e-3 m^2)"
        name = f"{task.trajectory_id} {task.controller}"
        if self.tty:
            width = 28
            fill = int(width * self.done / self.total)
            bar = "#" * fill + "-" * (width - fill)
            fails = f" {self.failed} failed" if self.failed else ""
            self.stream.write(f"\r\x1b[2K[{bar}] {self.done}/{self.total} {el:5.1f} s{fails}  {name}")
            if outcome.error is not None:
                self.stream.write(f"\n{name}: {what}\n")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"campaign: {self.done}/{self.total} {name} {what} [{el:.1f} s]\n")
        self.stream.flush()


def _warm_up(controllers: Sequence[str]) -> None:
    # Import the pipeline (and matplotlib) and load each controller's compiled
    # kernel in the parent before forking, so every worker starts with them
    # instead of paying ~1-2 s per controller again.
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot  # noqa: F401

    import firmware_model.crazyflie.simulator  # noqa: F401
    import hil.plots  # noqa: F401
    import hil.simulate  # noqa: F401
    import safety.guard  # noqa: F401
    import trajectories.smoothing  # noqa: F401

    hil.simulate.warm_up(list(controllers))
    # Keep the warmed objects out of the collector's reach so the workers'
    # garbage collections do not touch (and so copy) the pages they share.
    gc.freeze()


@dataclass(frozen=True)
class CompareJob:
    """One trial's comparison figure: every controller's response over the reference (paper Fig. 3)."""

    trajectory_id: str
    mode: str
    runs: tuple[tuple[str, str, dict], ...]  # (controller, run directory, {"x": mse, "z": mse})
    path: str  # the PNG to write


def compare_trial(job: CompareJob) -> str | None:
    """Write one comparison figure; return None, or the one-line reason it failed."""
    from hil.plots import plot_comparison
    from hil.rundir import FLIGHT_CSV, read_flight_csv

    try:
        flights = {c: read_flight_csv(Path(d) / FLIGHT_CSV) for c, d, _ in job.runs}
        plot_comparison(job.trajectory_id, job.mode, flights, {c: m for c, _, m in job.runs}, Path(job.path))
    except Exception as exc:  # reported, and fails the campaign, like a failed run
        return f"comparison plot {job.path}: {type(exc).__name__}: {exc}"
    return None


class _Comparisons:
    """Collects finished runs and yields a CompareJob when every controller of a trial has succeeded."""

    def __init__(self, tasks: Sequence[Task], plots_dir: Path | None) -> None:
        self.plots_dir = plots_dir
        self.expected: dict[str, int] = {}
        self.rank = {(t.trajectory_id, t.controller): k for k, t in enumerate(tasks)}  # --controllers order
        for t in tasks:
            self.expected[t.trajectory_id] = self.expected.get(t.trajectory_id, 0) + 1
        self.done: dict[str, list[Outcome]] = {}

    def add(self, o: Outcome) -> CompareJob | None:
        if self.plots_dir is None:
            return None
        runs = self.done.setdefault(o.task.trajectory_id, [])
        runs.append(o)
        if len(runs) < self.expected[o.task.trajectory_id] or any(r.error for r in runs):
            return None
        runs.sort(key=lambda r: self.rank[(r.task.trajectory_id, r.task.controller)])
        return CompareJob(
            trajectory_id=o.task.trajectory_id, mode=o.row["mode"],
            runs=tuple((r.task.controller, r.task.out_dir, {"x": r.row["mse_x"], "z": r.row["mse_z"]}) for r in runs),
            path=str(self.plots_dir / f"{o.task.trajectory_id}.png"),
        )


def execute(tasks: Sequence[Task], jobs: int, progress: Progress | None = None,
            plots_dir: Path | None = None) -> tuple[list[Outcome], list[str]]:
    """Run ``tasks`` on ``jobs`` processes (1: in this process); return outcomes in task order and plot errors.

    With ``plots_dir``, each trial whose runs all succeeded also gets its
    comparison figure ``plots_dir/<trial>.png``, drawn on the pool as soon as
    its last run finishes.
    """
    order = sorted(range(len(tasks)), key=lambda i: -tasks[i].duration_s)
    outcomes: dict[int, Outcome] = {}
    comparisons = _Comparisons(tasks, plots_dir)
    if plots_dir is not None:
        plots_dir.mkdir(parents=True, exist_ok=True)
    errors: list[str] = []
    if jobs <= 1 or len(tasks) <= 1:
        for i in order:
            outcomes[i] = run_task(tasks[i])
            if progress:
                progress.update(outcomes[i])
            job = comparisons.add(outcomes[i])
            err = compare_trial(job) if job else None
            if err:
                errors.append(err)
        return [outcomes[i] for i in range(len(tasks))], errors
    _warm_up(sorted({t.controller for t in tasks}))
    # fork, explicitly (Python 3.14 defaults to forkserver): the workers inherit
    # the warmed pipeline, and spawn-style starts would re-run `python -m hil`.
    ctx = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=ctx) as pool:
        futures: dict[Future, int] = {pool.submit(run_task, tasks[i]): i for i in order}
        plot_futures: dict[Future, str] = {}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                if fut in plot_futures:
                    try:
                        err = fut.result()
                    except Exception as exc:  # the worker process itself died
                        err = f"comparison plot {plot_futures[fut]}: worker failed: {exc}"
                    if err:
                        errors.append(err)
                    continue
                i = futures[fut]
                try:
                    outcomes[i] = fut.result()
                except Exception as exc:  # the worker process itself died (killed, out of memory)
                    outcomes[i] = Outcome(tasks[i], error=f"worker failed: {type(exc).__name__}: {exc}")
                if progress:
                    progress.update(outcomes[i])
                job = comparisons.add(outcomes[i])
                if job:
                    pf = pool.submit(compare_trial, job)
                    plot_futures[pf] = job.path
                    pending.add(pf)
    gc.unfreeze()  # the workers are gone: the parent's objects are collectable again
    return [outcomes[i] for i in range(len(tasks))], errors


def run_campaign(specs: Sequence[str], controllers: Sequence[str], feedforward: bool, jobs: int, out_dir: str | Path,
                 profile_path: str | None = None, progress_stream: TextIO | None = None) -> CampaignResult:
    """Run every trial x controller, write mse.md, dtw.md, summary.csv and the run directories; return the result."""
    out = Path(out_dir)
    tasks = plan(specs, controllers, feedforward, profile_path, out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the campaign directory: {exc.strerror}") from None
    start = time.perf_counter()
    outcomes, plot_errors = execute(tasks, jobs, Progress(len(tasks), progress_stream), plots_dir=out / "plots")
    for err in plot_errors:
        (progress_stream or sys.stderr).write(f"campaign: FAILED: {err}\n")
    mse_md, dtw_md = tables(outcomes, RunMode.of(feedforward))
    write_atomic(out / "mse.md", mse_md)
    write_atomic(out / "dtw.md", dtw_md)
    write_atomic(out / "summary.csv", summary_csv(outcomes))
    if outcomes:
        from hil.summary_plot import plot_summary

        plot_summary(out / "summary.csv", out / "summary.png")
    return CampaignResult(directory=out, outcomes=tuple(outcomes), wall_s=time.perf_counter() - start,
                          mse_md=mse_md, dtw_md=dtw_md, plot_errors=tuple(plot_errors))


def default_jobs() -> int:
    """Return the default --jobs: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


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
