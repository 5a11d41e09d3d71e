"""`hil campaign [TRAJ ...]`: trials x controllers in-process, in parallel; the paper's MSE and DTW tables."""

from __future__ import annotations

import argparse
import gc
import sys
import time

from firmware_model.options import Controller
from trajectories.errors import values

ORDER = 40
DEFAULT_CONTROLLERS = f"{Controller.PID},{Controller.MELLINGER}"  # the paper's two


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `campaign` subcommand."""
    p = sub.add_parser(
        "campaign",
        help="fly trials x controllers in-process and write the paper's MSE and DTW tables",
        description=(
            "Fly every TRAJ (default: the 13 bundled trials) with every controller on the in-process emulated "
            "Crazyflie, in parallel. Writes DIR/mse.md and DIR/dtw.md (the paper's Tables II and III layout, "
            "MSE in 1e-3 m^2), DIR/summary.csv and one run directory per trial and controller."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", nargs="*",
                   help="bundled trial ids or trajectory CSV files (default: all bundled)")
    p.add_argument("--controllers", default=DEFAULT_CONTROLLERS, metavar="LIST",
                   help=f"comma-separated, of {', '.join(values(Controller))} (default: {DEFAULT_CONTROLLERS})")
    p.add_argument("--feedforward", action="store_true",
                   help="fly the feasible reference through the inverse of the vehicle's identified response, with "
                        "velocity and acceleration (mellinger, lee; pid gets the anticipating positions)")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="parallel runs (default: number of cores)")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile for every run (default: built-in)")
    p.add_argument("--gains", metavar="GAINS.toml", default=None,
                   help="controller gains by the firmware's parameter names (as written by `hil tune`)")
    p.add_argument("--no-plots", dest="plots", action="store_false",
                   help="tables only: no figures (neither the runs' nor the per-trial comparisons)")
    p.add_argument("--executor", metavar="E", default="local",
                   help="where the runs go: 'local' processes (default) or 'dask://HOST:PORT', a running "
                        "Dask distributed scheduler (its workers must import this project)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="campaign directory (default: runs/campaign-<UTC timestamp>)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil campaign`; return the exit code."""
    # The imports and kernel loads ahead make ~1e6 objects that live as long as the process, and no garbage:
    # the collector's full passes over them cost the (serial) start-up 0.1-0.15 s. warm_up freezes them and
    # turns it back on, before any worker is forked; the finally covers the paths that never warm up here.
    gc.disable()
    try:
        return _run(args)
    finally:
        gc.enable()


def _run(args: argparse.Namespace) -> int:
    from hil.batch import campaign
    from hil.batch.executor import parse_executor
    from hil.inputs.gains import load_gains
    from trajectories.dataset import bundled_ids
    from trajectories.errors import InputError

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs: must be at least 1, got {args.jobs}")
    jobs = args.jobs or campaign.default_jobs()
    parse_executor(args.executor)  # a malformed --executor is refused before anything runs
    gains = load_gains(args.gains)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    specs = list(args.traj) or list(bundled_ids())
    out = args.out or f"runs/campaign-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"
    result = campaign.run_campaign(specs, controllers, args.feedforward, jobs, out, profile_path=args.profile,
                                   plots=args.plots, executor=args.executor, gains=gains)
    print(result.mse_md)
    print(result.dtw_md)
    ok = len(result.runs) - len(result.failures)
    print(f"campaign: {ok}/{len(result.runs)} runs in {result.wall_s:.1f} s on {result.executor}; "
          f"tables and summary.csv in {result.directory}")
    sys.stdout.flush()
    campaign.raise_if_failed(result)
    return 0
