"""What `hil tune` writes: GAINS.toml, and a report directory (report.md, trials.csv, per_trial.csv, history.png).

    REPORT/report.md      best gains vs defaults, the objective and constraints, MSE and lag over the whole
                          trials, best vs defaults, per trial
    REPORT/trials.csv     one row per evaluation: number, gains (firmware names), objective, constraints, feasible
    REPORT/per_trial.csv  per trial: MSE and |lag| with the defaults and with the best gains (whole trials)
    REPORT/history.png    the optimisation history: each evaluation's objective and the best so far
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from hil.batch.tune import CONSTRAINTS, UNITS, TuneResult
from hil.inputs.gains import render_gains
from hil.rundir.directory import write_atomic


def gains_text(res: TuneResult) -> str:
    """Return the GAINS.toml text of the best gain set (firmware names), with a header saying how it was found."""
    cfg = res.config
    header = (f"kickflight gains, written by hil tune --controller {cfg.controller} --objective {cfg.objective} "
              f"--budget {cfg.budget} --seed {cfg.seed}\n"
              f"trials: {' '.join(res.trial_ids)}\n"
              f"{cfg.objective} over the whole trials: {res.best_full.objective:.6g} {UNITS[cfg.objective]} "
              f"(defaults {res.default_full.objective:.6g})")
    return render_gains({cfg.controller: res.model_gains()}, header=header)


def _mean(xs: tuple[float, ...]) -> float:
    return sum(xs) / len(xs) if xs else math.nan


def _change(new: float, old: float) -> str:
    return f"{(new - old) / old * 100.0:+.1f} %" if old else "n/a"


def report_md(res: TuneResult, files: list[str]) -> str:
    """Return report.md."""
    cfg, b, d = res.config, res.best_full, res.default_full
    feasible = sum(r.evaluation.feasible for r in res.records)
    lines = [
        f"# hil tune: {cfg.controller}, objective {cfg.objective}", "",
        f"{len(res.records)} evaluations ({feasible} feasible) of {len(res.trial_ids)} trials "
        f"({', '.join(res.trial_ids)}) in {res.wall_s:.1f} s on {res.executor}; seed {cfg.seed}; search flew each "
        f"trial's first {cfg.window_s if cfg.window_s is not None else 'all'} s after {cfg.settle_s} s hover. "
        f"Best: evaluation #{res.best.number}.", "",
        "Constraints: motor at the PWM cap at most "
        f"{cfg.max_saturation * 100:.1f} % of ticks; 5 cm hover step settled within 1 cm after 3 s; fence respected.",
        "", "## Gains (firmware names)", "", "| parameter | default | best | change |", "|---|---:|---:|---:|",
    ]
    for fw, v in res.best.params.items():
        lines.append(f"| {fw} | {res.defaults[fw]:.6g} | {v:.6g} | {_change(v, res.defaults[fw])} |")
    lines += ["", "## Over the whole trials (2 s settle, as `hil simulate`)", "",
              "| | defaults | best | change |", "|---|---:|---:|---:|"]
    for metric, scale, unit in (("mse", 1e3, "1e-3 m^2"), ("lag", 1.0, "s")):
        old, new = _mean(d.scores[metric]), _mean(b.scores[metric])
        lines.append(f"| mean {metric} ({unit}) | {old * scale:.4f} | {new * scale:.4f} | {_change(new, old)} |")
    lines.append(f"| max motor saturation | {max(d.saturation) * 100:.2f} % | {max(b.saturation) * 100:.2f} % | |")
    lines += ["", "Per trial: per_trial.csv; every evaluation: trials.csv.", ""]
    lines += [f"![{f}]({f})" for f in files if f.endswith(".png")]
    return "\n".join(lines) + "\n"


def trials_csv(res: TuneResult) -> str:
    """Return trials.csv: one row per evaluation."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(res.defaults)
    w.writerow(["number", *names, f"objective_{res.config.objective}", *CONSTRAINTS, "feasible", "trials_flown",
                "error"])
    for r in res.records:
        ev = r.evaluation
        w.writerow([r.number, *(f"{r.params[n]:.9g}" for n in names), f"{ev.objective:.9g}",
                    *(f"{c:.6g}" for c in ev.constraints), int(ev.feasible), ev.flown, ev.error or ""])
    return buf.getvalue()


def per_trial_csv(res: TuneResult) -> str:
    """Return per_trial.csv: MSE and |lag| per trial, defaults and best, over the whole trials."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["trial", "mse_default", "mse_best", "lag_default_s", "lag_best_s", "saturation_default",
                "saturation_best"])
    d, b = res.default_full, res.best_full
    for k, tid in enumerate(res.trial_ids):
        w.writerow([tid, f"{d.scores['mse'][k]:.9g}", f"{b.scores['mse'][k]:.9g}", f"{d.scores['lag'][k]:.6g}",
                    f"{b.scores['lag'][k]:.6g}", f"{d.saturation[k]:.6g}", f"{b.saturation[k]:.6g}"])
    return buf.getvalue()


def history_png(res: TuneResult, path: Path) -> None:
    """Write the optimisation history: each feasible evaluation's objective, infeasible ones marked, best so far."""
    import matplotlib  # lazy: matplotlib (~2.6 s to import), only when this runs

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # lazy: matplotlib (~2.6 s to import), only when this runs

    fig, ax = plt.subplots(figsize=(8, 4))
    ok = [r for r in res.records if r.evaluation.feasible]
    bad = [r for r in res.records if not r.evaluation.feasible and r.evaluation.error is None]
    ax.scatter([r.number for r in ok], [r.evaluation.objective for r in ok], s=6, color="tab:blue",
               label="feasible")
    ax.scatter([r.number for r in bad], [r.evaluation.objective for r in bad], s=6, color="tab:red", marker="x",
               label="constraint violated")
    best, xs, ys = math.inf, [], []
    for r in res.records:
        if r.evaluation.feasible and r.evaluation.objective < best:
            best = r.evaluation.objective
        xs.append(r.number)
        ys.append(best)
    ax.step(xs, ys, where="post", color="black", lw=1.2, label="best so far")
    ax.axhline(res.records[0].evaluation.objective, color="gray", ls="--", lw=0.8, label="defaults")
    ax.set_yscale("log")
    ax.set_xlabel("evaluation")
    ax.set_ylabel(f"{res.config.objective} [{UNITS[res.config.objective]}]")
    ax.grid(True, lw=0.3, alpha=0.6)
    ax.legend(fontsize=8)
    fig.suptitle(f"hil tune {res.config.controller}: optimisation history", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_outputs(res: TuneResult, gains_path: Path, report_dir: Path) -> None:
    """Write GAINS.toml (atomically) and the report directory."""
    report_dir.mkdir(parents=True, exist_ok=True)
    write_atomic(report_dir / "trials.csv", trials_csv(res))
    write_atomic(report_dir / "per_trial.csv", per_trial_csv(res))
    history_png(res, report_dir / "history.png")
    write_atomic(report_dir / "report.md", report_md(res, ["history.png"]))
    write_atomic(gains_path, gains_text(res))
