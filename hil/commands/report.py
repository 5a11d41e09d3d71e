"""`hil report DIR`: re-render report.md and the plots of a run directory from flight.csv and metrics.json."""

from __future__ import annotations

import argparse

ORDER = 80


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `report` subcommand."""
    p = sub.add_parser(
        "report",
        help="re-render report.md and plots of a run directory",
        description=("Re-render DIR/report.md and DIR/plots/*.png from DIR/flight.csv and DIR/metrics.json, and list "
                     "the parameters of DIR/params.json that differ from their defaults."),
    )
    p.add_argument("dir", metavar="DIR", help="a run directory written by simulate, campaign or fly")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil report`; return the exit code."""
    from pathlib import Path

    from hil.rundir.directory import PLOTS_DIR, REPORT_MD, render_report

    metrics = render_report(args.dir)
    d = Path(args.dir)
    plots = sorted(p.name for p in (d / PLOTS_DIR).glob("*.png"))
    print(f"report: {d / REPORT_MD} ({metrics.trajectory} {metrics.controller}, {len(plots)} plots in {d / PLOTS_DIR})")
    from hil.rundir.params import differences, read_params

    params = read_params(d)
    if params is not None:
        diff = differences(params)
        print(f"params: {len(params.get('params') or {})} in force ({params.get('source')}); "
              + (f"{len(diff)} differ from the defaults:" if diff else "all at their defaults"))
        for name, value, default in diff:
            print(f"  {name} = {value:.6g} (default {default:.6g})")
    return 0
