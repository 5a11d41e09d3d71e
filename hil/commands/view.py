"""`hil view DIR`: replay a finished run directory in the live view of `hil fly --view`."""

from __future__ import annotations

import argparse

ORDER = 85


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `view` subcommand."""
    p = sub.add_parser(
        "view",
        help="replay a run directory in the browser view of `hil fly --view`",
        description=(
            "Serve the live view of `hil fly --view` for a finished run on http://127.0.0.1:P: from DIR/session.mcap "
            "(fly: setpoints, telemetry, mocap, events) or, for simulate and campaign runs, from DIR/flight.csv. "
            "Runs until Ctrl-C. Exit 0 stopped, 2 not a run directory or the port is taken."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="a run directory written by fly, simulate or campaign")
    p.add_argument("--view-port", type=int, default=None, metavar="P", help="port (default 5006; 0: any free one)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil view`; return the exit code."""
    import sys

    from hil.stop_signal import StopSignal
    from hil.view.server import DEFAULT_PORT, ViewServer, load_run

    model = load_run(args.dir)
    server = ViewServer(model, DEFAULT_PORT if args.view_port is None else args.view_port).start()
    print(f"view: {args.dir} at {server.url} (Ctrl-C to stop)")
    sys.stdout.flush()
    with StopSignal() as stop:  # Ctrl-C or SIGTERM
        stop.wait()
    server.stop()
    return 0
