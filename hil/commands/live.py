"""`hil live --vehicle V --pose KEY --rule R`: the infant's kicks drive the robot as they happen."""

from __future__ import annotations

import argparse
import sys

from firmware_model.options import Controller
from hil.commands.fly import add_view_options, view_port
from trajectories.errors import values

ORDER = 75


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `live` subcommand."""
    from hil.live.rules import RuleName

    p = sub.add_parser(
        "live", help="a live contingency session: a pose stream drives the vehicle as it arrives",
        description=(
            "Take off to the placement origin, then fly the pose stream KEY (docs/CONTRACT.md, \"Pose stream\") "
            "sample by sample: confidence and jump gates, a Kalman filter of the ankle, prediction ahead by the "
            "source's latency plus the vehicle's delay, placement, the safety guard, the setpoint. Between samples "
            "the last target is held; no accepted sample for --pose-timeout: hover --hover s, then land (exit 1). "
            "Ends when the source sends its end record, after --duration or the last --protocol phase; Ctrl-C "
            "lands (exit 1). Writes "
            "flight.csv, latency.csv, kicks.csv, rewards.csv, phases.csv, telemetry.csv, session.tlog, session.mcap "
            "(with the pose, kicks, rewards and phases; `hil view DIR` replays it), params.json, metrics.json, "
            "report.md (the kick rate per phase). Exit 0 done, "
            "1 aborted, 2 bad input, 3 refused by the safety check."))
    p.add_argument("--vehicle", required=True, metavar="emulated|MAVLINK_URL",
                   help="'emulated' (start `hil emulate`) or a pymavlink URL, as for `hil fly`")
    p.add_argument("--pose", required=True, metavar="pose/SUBJECT/KEYPOINT", help="the pose stream key to follow")
    p.add_argument("--rule", default=None, choices=values(RuleName),
                   help="mirror: follow the ankle; reward: hover and answer each detected kick with a bob whose "
                        "height follows the kick's vigour; none: hover (default mirror)")
    p.add_argument("--protocol", default=None, metavar="FILE",
                   help="phases (TOML [[phase]] name, duration_s, rule, calibrate): e.g. baseline / acquisition / "
                        "extinction; the kick amplitude is calibrated on the baseline")
    p.add_argument("--controller", default=Controller.PID.value, choices=values(Controller), metavar="CONTROLLER",
                   help=f"{', '.join(values(Controller))}: the emulated vehicle's controller (default pid)")
    p.add_argument("--profile", metavar="LAB.toml", default=None, help="lab profile (default: built-in defaults)")
    p.add_argument("--no-predict", action="store_true",
                   help="follow the filtered ankle as captured, without prediction (the baseline)")
    p.add_argument("--vehicle-delay", type=float, default=None, metavar="S",
                   help="the vehicle's delay the prediction covers (default: identified from the emulator)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="end the live phase after S seconds")
    p.add_argument("--pose-timeout", type=float, default=1.0, metavar="S",
                   help="no accepted sample for S seconds: the pose is lost (default 1)")
    p.add_argument("--hover", type=float, default=2.0, metavar="S", help="hover after a lost pose, then land (2)")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="emulated instance N; without --zenoh-config the pose source is on tcp/127.0.0.1:17300+N")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh JSON5 config of the pose session")
    p.add_argument("--out", metavar="DIR", default=None, help="run directory (default runs/live-...)")
    add_view_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run `hil live`; return the exit code."""
    from hil.live.run import LiveOptions, live
    from trajectories.errors import FlightAborted

    opts = LiveOptions(vehicle=args.vehicle, pose=args.pose, rule=args.rule, protocol=args.protocol,
                       controller=args.controller,
                       profile=args.profile, predict=not args.no_predict, vehicle_delay_s=args.vehicle_delay,
                       duration_s=args.duration, pose_timeout_s=args.pose_timeout, hover_s=args.hover,
                       instance=args.instance, zenoh_config=args.zenoh_config, out=args.out,
                       view_port=view_port(args))
    result = live(opts, log=lambda line: print(line, file=sys.stderr, flush=True))
    print(result.summary)
    sys.stdout.flush()
    if not result.outcome.completed:
        raise FlightAborted(f"{result.outcome.reason} (run directory: {result.directory})")
    return 0
