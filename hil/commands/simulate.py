"""`hil simulate TRAJ --controller C`: fly a trajectory in-process (no MAVLink) and write a run directory."""

from __future__ import annotations

import argparse
import sys
import time

from firmware_model.options import Controller
from trajectories.errors import values

ORDER = 30


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `simulate` subcommand."""
    p = sub.add_parser(
        "simulate",
        help="fly a trajectory on the in-process emulated Crazyflie and score it",
        description=(
            "Fly TRAJ (a bundled trial id or a trajectory CSV) on the in-process emulated Crazyflie 2.x: "
            "setpoints at the trajectory's frame rate, placed by the lab profile, through the safety guard. "
            "Writes a run directory (flight.csv, metrics.json, report.md, plots/) and prints the scores."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    p.add_argument("--controller", required=True, choices=values(Controller), metavar="CONTROLLER",
                   help=", ".join(values(Controller)))
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("--feedforward", action="store_true",
                   help="fly the feasible reference through the inverse of the vehicle's identified response, with "
                        "velocity and acceleration (mellinger, lee; pid gets the anticipating positions)")
    p.add_argument("--correction", metavar="CORRECTION.csv", default=None,
                   help="add a `hil learn` correction to the feedforward setpoints (implies --feedforward)")
    p.add_argument("--gains", metavar="GAINS.toml", default=None,
                   help="controller gains by the firmware's parameter names (as written by `hil tune`)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="run directory (default: runs/<trial>-<controller>[-ff]-<UTC timestamp>)")
    p.set_defaults(func=run)


def default_out(trajectory_id: str, controller: str, feedforward: bool) -> str:
    """Return the default run directory name under runs/."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return f"runs/{trajectory_id}-{controller}{'-ff' if feedforward else ''}-{stamp}"


def run(args: argparse.Namespace) -> int:
    """Run `hil simulate`; return the exit code."""
    from hil.batch import simulate
    from hil.inputs.gains import load_gains
    from trajectories.errors import FlightAborted

    gains = load_gains(args.gains)
    spec = simulate.prepare(args.traj, args.controller, args.feedforward, args.profile,
                            gains=gains.for_controller(args.controller) if gains else (),
                            correction_path=args.correction)
    out = args.out or default_out(spec.trajectory.id, spec.controller, spec.feedforward)
    try:
        result = simulate.run(spec, out)
    except FlightAborted:
        sys.stdout.flush()
        raise
    report = simulate.envelope_check(spec.trajectory, spec.profile)
    print(simulate.summary_table(result, report.refusal_summary() if report.violations else None))
    print(f"run directory: {result.directory} (report: {result.directory / 'report.md'})")
    sys.stdout.flush()
    return 0
