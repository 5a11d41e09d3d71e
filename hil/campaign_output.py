"""A campaign's progress line and its per-trial comparison figures (plots/<trial>.png, paper Fig. 3).

The tables and summary.csv are ``hil.campaign_tables``.
"""

from __future__ import annotations

import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Sequence, TextIO

from hil.metrics import Flight

if TYPE_CHECKING:
    from hil.campaign import Outcome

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
