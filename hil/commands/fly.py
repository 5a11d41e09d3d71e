"""`hil fly TRAJ --vehicle emulated|URL`: fly a trajectory over MAVLink and write a run directory."""

from __future__ import annotations

import argparse
import sys

from firmware_model.options import Controller, MocapMode, StreamMode
from trajectories.errors import values

ORDER = 70


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `fly` subcommand."""
    p = sub.add_parser(
        "fly",
        help="fly a trajectory over MAVLink on the emulated vehicle or a real one, and score it",
        description=(
            "Replay TRAJ (a bundled trial id or a trajectory CSV) as position setpoints at video rate over "
            "MAVLink: connect, pre-flight checks, arm, take off to the placed start point, OFFBOARD, replay, "
            "hold, land. Every setpoint passes the safety guard; runtime monitors land (or hold) the vehicle "
            "on a fence breach or a stale estimate. `--vehicle emulated` starts `hil emulate` as a child and "
            "stops it. Writes flight.csv, telemetry.csv, session.tlog, metrics.json, report.md and plots/. "
            "Ctrl-C lands and exits 1; a second Ctrl-C disarms at once. Exit 0 done, 1 aborted, 2 bad input, "
            "3 refused by the safety check."
        ),
    )
    p.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    p.add_argument("--vehicle", required=True, metavar="emulated|MAVLINK_URL|crazyflie:URI|crazyflie:emulated",
                   help="'emulated' (start `hil emulate`), crazyflie:CFLIB_URI (start `hil gateway`), "
                        "crazyflie:emulated (the CRTP emulator + the gateway), or a pymavlink URL: "
                        "udpin:0.0.0.0:14540 (PX4 SITL), udpout:HOST:PORT, tcp:HOST:PORT, serial:/dev/ttyACM0:921600")
    p.add_argument("--controller", default=Controller.PID.value, choices=values(Controller), metavar="CONTROLLER",
                   help=f"{', '.join(values(Controller))}: the emulated vehicle's controller (a label for a real one); "
                        f"default {Controller.PID}")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("--feedforward", action="store_true",
                   help="fly the feasible reference through the inverse of the vehicle's identified response "
                        "(velocity and acceleration in each setpoint, type_mask 2048, for mellinger and lee)")
    p.add_argument("--correction", metavar="CORRECTION.csv", default=None,
                   help="add a `hil learn` correction to the feedforward setpoints (implies --feedforward)")
    p.add_argument("--response-from", metavar="RUN_DIR", default=None,
                   help="with --feedforward: identify the vehicle's response (and delay) from a previous run directory "
                        "of this vehicle (best a position-mode run) instead of the emulator's")
    p.add_argument("--lag-switch", type=float, default=None, metavar="SECONDS",
                   help="watch the windowed DTW lag during the replay and switch the controller (mellinger, lee, pid "
                        "in turn) when it exceeds SECONDS; each switch is logged and in report.md (emulated vehicle)")
    p.add_argument("--speed", type=float, default=1.0, metavar="S",
                   help="run the emulated vehicle S times faster than real time; the host follows its clock")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="emulated instance N: the host listens on UDP 14540+N (default 0)")
    p.add_argument("--mocap", choices=values(MocapMode), default=MocapMode.INTERNAL.value,
                   help="internal: the vehicle's own estimate; zenoh: virtual mocap -> bridge -> vehicle, "
                        "measured positions from the bridge")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="run directory (default: runs/<trial>-<controller>[-ff]-fly-<UTC timestamp>)")
    p.add_argument("--signing-key", metavar="FILE", default=None,
                   help="MAVLink 2 signing key file (32 raw bytes or 64 hex digits), shared with the vehicle")
    add_view_options(p)
    p.add_argument("--stream", choices=values(StreamMode), default=StreamMode.SETPOINT.value,
                   help="setpoint: a low-level position setpoint per video frame (default); goto: a high-level goTo "
                        "to the trajectory's next point instead (Crazyswarm's high-level commands; crazyflie:... only)")
    p.add_argument("--goto-every", type=int, default=1, metavar="N",
                   help="with --stream goto: a goTo every N frames, to the point N frames ahead, N frame periods long "
                        "(default 1)")
    p.add_argument("--zenoh-config", metavar="FILE", default=None,
                   help="zenoh JSON5 config of the host's session (--mocap zenoh with a real vehicle; "
                        "mocap_bridge/README.md shows mutual TLS and access control)")
    p.add_argument("--gains", metavar="GAINS.toml", default=None,
                   help="controller gains by the firmware's parameter names (`hil tune -o`), written to the vehicle "
                        "over PARAM_SET and read back before preflight")
    p.set_defaults(func=run)


def add_view_options(p: argparse.ArgumentParser) -> None:
    """Add --view and --view-port (`hil fly`, `hil live`)."""
    p.add_argument("--view", action="store_true",
                   help="serve a live view of the session in the browser on http://127.0.0.1:P (printed at start)")
    p.add_argument("--view-port", type=int, default=None, metavar="P",
                   help="port of the live view (default 5006; 0 picks a free one); implies --view")


def view_port(args: argparse.Namespace) -> int | None:
    """Return the live view's port of --view/--view-port, or None without a view."""
    from hil.view.server import DEFAULT_PORT

    if args.view_port is not None:
        return args.view_port
    return DEFAULT_PORT if args.view else None


def run(args: argparse.Namespace) -> int:
    """Run `hil fly`; return the exit code."""
    from hil.fly.flight import FlyOptions, fly
    from trajectories.errors import FlightAborted

    opts = FlyOptions(traj=args.traj, vehicle=args.vehicle, controller=args.controller, profile=args.profile,
                      feedforward=args.feedforward or args.correction is not None,
                      correction=args.correction, lag_switch=args.lag_switch,
                      response_from=args.response_from, speed=args.speed, instance=args.instance, mocap=args.mocap,
                      out=args.out, signing_key=args.signing_key, zenoh_config=args.zenoh_config,
                      gains=args.gains, view_port=view_port(args), stream=args.stream,
                      goto_every=args.goto_every)
    result = fly(opts)
    print(result.summary)
    sys.stdout.flush()
    outcome = result.outcome
    if not outcome.completed:
        if outcome.landed:
            tail = "; the vehicle landed"
        elif outcome.lost and outcome.lost != outcome.reason:
            tail = f"; then {outcome.lost}: landing not confirmed"
        else:
            tail = ""
        raise FlightAborted(f"{outcome.reason}{tail} (run directory: {result.directory})")
    return 0
