"""What a campaign writes besides the run directories: the paper's tables, summary.csv, comparison figures, progress.

mse.md and dtw.md follow the paper's Tables II and III layout (one column per
trial, rows "x <controller>" then "z <controller>"); summary.csv has one row
per run (``SUMMARY_COLUMNS``); plots/<trial>.png overlays every controller's
response on the reference per axis (paper Fig. 3).
"""

from __future__ import annotations

import csv
import io
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence, TextIO

from hil.metrics import Flight

if TYPE_CHECKING:
    from hil.campaign import Outcome

SUMMARY_COLUMNS = ("trajectory", "controller", "mode", "mse_x", "mse_z", "dtw_x", "dtw_z", "lag_x_s", "lag_z_s",
                   "samples", "duration_s", "clamped", "breaches", "guard_max_shift_mm", "sim_wall_s", "status", "run_dir")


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
    from hil.plots import plot_comparison

    try:
        with tempfile.TemporaryDirectory(prefix="kickflight-compare-") as tmp:
            png = Path(tmp) / "compare.png"
            plot_comparison(job.trajectory_id, job.mode, {c: f for c, f, _ in job.runs},
                            {c: m for c, _, m in job.runs}, png)
            return None, png.read_bytes()
    except Exception as exc:  # reported, and fails the campaign, like a failed run
        return f"comparison plot {job.path}: {type(exc).__name__}: {exc}", b""


def comparison_jobs(outcomes: Sequence[Outcome], plots_dir: Path) -> list[CompareJob]:
    """Return one CompareJob per trial whose runs all succeeded (controllers in table order)."""
    from hil.rundir import FLIGHT_CSV, read_flight_csv

    by_trial: dict[str, list[Outcome]] = {}
    for o in outcomes:
        by_trial.setdefault(o.task.trajectory_id, []).append(o)
    jobs = []
    for trial, runs in by_trial.items():
        if any(r.error is not None for r in runs):
            continue
        jobs.append(CompareJob(
            trajectory_id=trial, mode=runs[0].row["mode"],
            runs=tuple((r.task.controller, read_flight_csv(Path(r.task.out_dir) / FLIGHT_CSV),
                        {"x": r.row["mse_x"], "z": r.row["mse_z"]}) for r in runs),
            path=str(plots_dir / f"{trial}.png")))
    return jobs


def _table(outcomes: Sequence[Outcome], metric: str, scale: float, title: str) -> str:
    trials: list[str] = []
    controllers: list[str] = []
    cell: dict[tuple[str, str], Outcome] = {}
    for o in outcomes:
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
                o = cell.get((t, c))
                v = None if o is None or o.error is not None else o.row.get(f"{metric}_{axis}")
                if o is not None and o.error is not None:
                    vals.append("failed")
                else:
                    vals.append("n/a" if v is None else f"{v * scale:.3f}")
            lines.append(f"| {axis} {c} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _shaping_note(outcomes: Sequence[Outcome]) -> str:
    # The guard's speed/acceleration shaping can move setpoints away from the
    # ankle path; where it moved them further than the profile's
    # max_deviation (which `hil check` refuses for a flight), say so, since the
    # scores are against the unshaped path.
    worst: dict[str, float] = {}
    limit = None
    for o in outcomes:
        if o.error is None and o.row["guard_max_shift_mm"] > o.row["max_deviation_mm"]:
            t = o.task.trajectory_id
            worst[t] = max(worst.get(t, 0.0), o.row["guard_max_shift_mm"])
            limit = o.row["max_deviation_mm"]
    if not worst:
        return ""
    listed = ", ".join(f"{t} ({mm:.1f} mm)" for t, mm in worst.items())
    return (f"\nThe safety guard's speed/acceleration shaping moved setpoints more than limits.max_deviation "
            f"({limit:.1f} mm) in: {listed}; scores are against the unshaped trajectory.\n")


def tables(outcomes: Sequence[Outcome], mode: str) -> tuple[str, str]:
    """Return the text of mse.md and dtw.md (paper Tables II and III layout)."""
    where = f"in-process simulation, {mode} mode"
    note = _shaping_note(outcomes)
    mse_md = _table(outcomes, "mse", 1e3, f"Mean squared error (all values in 1e-3 m^2), {where}") + note
    dtw_md = _table(outcomes, "dtw", 1.0, f"Dynamic Time Warping minimum path distance (m), {where}") + note
    return mse_md, dtw_md


def summary_csv(outcomes: Sequence[Outcome]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for o in outcomes:
        if o.error is None:
            w.writerow(["" if o.row[k] is None else (f"{o.row[k]:.9g}" if isinstance(o.row[k], float) else o.row[k])
                        for k in SUMMARY_COLUMNS])
        else:
            t = o.task
            row = {k: "" for k in SUMMARY_COLUMNS}
            row.update(trajectory=t.trajectory_id, controller=t.controller,
                       mode="feedforward" if t.feedforward else "position",
                       status="failed: " + o.error, run_dir=t.out_dir)
            w.writerow([row[k] for k in SUMMARY_COLUMNS])
    return buf.getvalue()


