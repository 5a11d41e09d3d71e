"""`hil learn TRAJ --controller C [--iterations N] [--runs DIR ...] [--profile LAB.toml] -o CORRECTION.csv`."""

from __future__ import annotations

import argparse
import sys

ORDER = 35


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `learn` subcommand."""
    p = sub.add_parser(
        "learn",
        help="learn setpoint corrections by iterative learning control (emulator, or recorded runs)",
        description=(
            "Iterative learning control on the setpoint corrections of TRAJ flown by CONTROLLER: without --runs, "
            "N in-process runs on the emulated Crazyflie, keeping the correction of the best run; with --runs, one "
            "update from the recorded run directories of any vehicle (their flight.csv, and the correction.csv they "
            "flew with). Writes CORRECTION.csv for `simulate|fly --correction`. Exit 2 on bad input."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    p.add_argument("--controller", required=True, metavar="CONTROLLER", help="pid, mellinger or lee")
    p.add_argument("--iterations", type=int, default=10, metavar="N", help="learning runs on the emulator (default 10)")
    p.add_argument("--runs", nargs="+", metavar="DIR", default=None, help="learn from these recorded run directories")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("-o", "--output", required=True, metavar="CORRECTION.csv", help="where to write the correction")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil learn`; return the exit code."""
    from hil.batch import simulate
    from hil.batch.learn import learn_emulator, learn_from_runs
    from hil.inputs.correction import write_correction
    from trajectories.errors import InputError
    from trajectories.files import prepare_output_file

    if args.iterations < 1 or args.iterations > 1000:
        raise InputError(f"--iterations: must be 1..1000, got {args.iterations}")
    prepare_output_file(args.output, "-o", "correction file")  # before the learning runs, not after them
    spec = simulate.prepare(args.traj, args.controller, False, args.profile)
    if args.runs:
        result = learn_from_runs(spec.trajectory, spec.profile, spec.controller, args.runs)
        print(f"learned from {len(args.runs)} run(s) of {spec.trajectory.id} ({spec.controller})")
    else:
        lateral = spec.trajectory.y is not None and float(spec.trajectory.y.max() - spec.trajectory.y.min()) > 0.0
        print(f"{'iteration':>9} {'MSE x [1e-3 m^2]':>17}" + (f" {'MSE y [1e-3 m^2]':>17}" if lateral else "")
              + f" {'MSE z [1e-3 m^2]':>17} {'guard shift [mm]':>17}")

        def show(it) -> None:
            y = f" {it.mse_y * 1e3:>17.4f}" if it.mse_y is not None else ""
            print(f"{it.index:>9} {it.mse_x * 1e3:>17.4f}{y} {it.mse_z * 1e3:>17.4f} {it.guard_shift_m * 1e3:>17.1f}")
            sys.stdout.flush()

        result = learn_emulator(spec.trajectory, spec.profile, spec.controller, args.iterations, progress=show)
        print(f"kept the correction of iteration {result.best}")
    path = write_correction(args.output, result.correction)
    print(f"correction: {path}")
    return 0
