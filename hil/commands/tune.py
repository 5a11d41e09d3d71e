"""`hil tune TRAJ ... --controller C -o GAINS.toml`: search a controller's gains on the emulator (optuna)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ORDER = 45


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `tune` subcommand."""
    p = sub.add_parser(
        "tune",
        help="search a controller's gains (firmware parameter names) over trials; write GAINS.toml",
        description=(
            "Search the gains of CONTROLLER, by the firmware's own parameter names, over the trials TRAJ (default: "
            "the 13 bundled) on the in-process emulated Crazyflie, minimising the mean MSE, DTW or |lag| on x and "
            "z, under constraints (motor saturation bound, stable hover, fence respected). Reproducible with "
            "--seed. Writes GAINS.toml (the best gains; load it with --gains) and a report directory."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", nargs="*",
                   help="bundled trial ids or trajectory CSV files (default: all bundled)")
    p.add_argument("--controller", required=True, metavar="C", help="pid, mellinger or lee")
    p.add_argument("--budget", type=int, default=200, metavar="N", help="evaluations of the trial set (default 200)")
    p.add_argument("--objective", default="mse", metavar="mse|dtw|lag", help="what to minimise (default mse)")
    p.add_argument("--executor", default="local", metavar="E",
                   help="'local' processes (default) or 'dask://HOST:PORT', a running Dask distributed scheduler")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="local worker processes (default: the cores)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="sampler seed: the same seed gives the same result")
    p.add_argument("--window", type=float, default=15.0, metavar="SECONDS",
                   help="fly each trial's first SECONDS while searching (default 15; 0: whole trials); the best "
                        "gains and the defaults are then compared over the whole trials")
    p.add_argument("--max-saturation", type=float, default=0.01, metavar="FRACTION",
                   help="largest fraction of ticks a motor may sit at the PWM cap (default 0.01)")
    p.add_argument("--batch", type=int, default=8, metavar="N", help="evaluations proposed at once (default 8)")
    p.add_argument("--feedforward", action="store_true", help="fly with velocity/acceleration feedforward")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in)")
    p.add_argument("-o", "--out", required=True, metavar="GAINS.toml", help="where to write the best gains")
    p.add_argument("--report", metavar="DIR", default=None, help="report directory (default: GAINS-tune/ next to it)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil tune`; return the exit code."""
    from hil.batch.executor import parse_executor
    from hil.batch.tune import TuneConfig, run_tune
    from hil.batch.tune_report import write_outputs
    from trajectories.dataset import bundled_ids
    from trajectories.errors import InputError

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs: must be at least 1, got {args.jobs}")
    parse_executor(args.executor)
    out = Path(args.out)
    if out.suffix != ".toml":
        raise InputError(f"-o {out}: expected a .toml file name")
    if not out.parent.is_dir():
        raise InputError(f"-o {out}: directory {out.parent} does not exist")
    report = Path(args.report) if args.report else out.with_name(f"{out.stem}-tune")
    cfg = TuneConfig(specs=tuple(args.traj) or tuple(bundled_ids()), controller=args.controller, budget=args.budget,
                     objective=args.objective, seed=args.seed, profile_path=args.profile, feedforward=args.feedforward,
                     window_s=None if args.window == 0 else args.window, max_saturation=args.max_saturation,
                     batch=args.batch)
    res = run_tune(cfg, executor=args.executor, jobs=args.jobs)
    write_outputs(res, out, report)
    b, d = res.best_full, res.default_full
    mse_b, mse_d = sum(b.scores["mse"]) / len(b.scores["mse"]), sum(d.scores["mse"]) / len(d.scores["mse"])
    lag_b, lag_d = sum(b.scores["lag"]) / len(b.scores["lag"]), sum(d.scores["lag"]) / len(d.scores["lag"])
    print(f"tune {cfg.controller}: {len(res.records)} evaluations in {res.wall_s:.1f} s on {res.executor}; "
          f"best #{res.best.number}")
    for fw, v in res.best.params.items():
        print(f"  {fw:<22} {res.defaults[fw]:>12.6g} -> {v:.6g}")
    print(f"whole trials: mean MSE {mse_d * 1e3:.4f} -> {mse_b * 1e3:.4f} (1e-3 m^2), "
          f"mean |lag| {lag_d:.3f} -> {lag_b:.3f} s")
    print(f"gains: {out}; report: {report / 'report.md'}")
    sys.stdout.flush()
    return 0
