"""The campaign's outputs as text: mse.md and dtw.md (the paper's Tables II and III layout) and summary.csv."""

from __future__ import annotations

import csv
import io
from typing import TYPE_CHECKING, Sequence

from hil.plan import RunMode

if TYPE_CHECKING:
    from hil.campaign import Outcome

SUMMARY_COLUMNS = ("trajectory", "controller", "mode", "mse_x", "mse_z", "dtw_x", "dtw_z", "lag_x_s", "lag_z_s",
                   "samples", "duration_s", "clamped", "breaches", "guard_max_shift_mm", "sim_wall_s", "status", "run_dir")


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
    """Return summary.csv: one row per run (scores, guard counts, status, run directory)."""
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
                       mode=RunMode.of(t.feedforward),
                       status="failed: " + o.error, run_dir=t.out_dir)
            w.writerow([row[k] for k in SUMMARY_COLUMNS])
    return buf.getvalue()
