"""`hil gateway`: a PX4-like MAVLink vehicle on instance N's SITL ports whose flight stack is a Crazyflie (cflib)."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys

from firmware_model.wire.ready import GATEWAY_READY

ORDER = 55


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `gateway` subcommand."""
    p = sub.add_parser(
        "gateway",
        help="put a PX4-like MAVLink face on a Crazyflie reached through cflib (radio://, usb://, udp://)",
        description=(
            "Connect to a Crazyflie with cflib and serve it as a PX4 vehicle on instance N's PX4 SITL ports "
            "(the endpoints, modes, OFFBOARD rules, failsafes, parameters and telemetry of `hil emulate`). "
            "Exit 2 on a malformed URI; exit 1 (nothing armed) when the Crazyflie does not answer in 10 s, its "
            "firmware is too old, or no Crazyradio is found. Runs until SIGINT/SIGTERM; stopped in flight it lands "
            "first (the Crazyflie's high-level commander) and exits once disarmed; a second signal stops the "
            "motors at once."
        ),
    )
    p.add_argument("--crazyflie", required=True, metavar="CFLIB_URI",
                   help="radio://0/80/2M/E7E7E7E7E7, usb://0 or udp://HOST:PORT (the emulator: udp://127.0.0.1:19850+N)")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="PX4 SITL instance: ports +N, system id 1+N")
    p.add_argument("--signing-key", metavar="FILE", default=None, help="MAVLink 2 signing key (as `hil emulate`)")
    p.add_argument("--profile", metavar="LAB.toml", default=None,
                   help="lab profile ([vehicle] sets the floor height; its [fence], the default profile's "
                        "without one, is the vehicle's geofence, as `hil emulate`'s)")
    p.add_argument("--mocap", choices=("internal", "zenoh"), default="internal",
                   help="zenoh: forward ODOMETRY/VISION_POSITION_ESTIMATE to the Crazyflie as external position")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="give up (exit 1) when the Crazyflie has not finished connecting after S s (default 10)")
    p.add_argument("--cache", metavar="DIR", default=None, help="cflib TOC cache directory (faster reconnects)")
    p.set_defaults(func=run)


def _report(text: str) -> None:
    """Tell the operator what the Crazyflie's link did (lost, back): one stderr line each."""
    sys.stderr.write(f"gateway: {text}\n")


def run(args: argparse.Namespace) -> int:
    """Run `hil gateway`; return the exit code."""
    from firmware_model.crazyflie.params import crazyflie2
    from firmware_model.gateway.stack import CflibCrazyflie
    from firmware_model.gateway.uri import check_uri
    from firmware_model.gateway.vehicle import GatewayVehicle
    from firmware_model.px4.geofence import FenceBox
    from firmware_model.px4.signing import load_signing_key
    from firmware_model.px4.vehicle import VehicleConfig
    from safety.profile import load_profile
    from trajectories.errors import InputError

    uri = check_uri(args.crazyflie)
    if not (0.0 < args.timeout <= 600.0):
        raise InputError(f"--timeout: must be in (0, 600] s, got {args.timeout:g}")
    logging.getLogger("cflib").setLevel(logging.CRITICAL)  # its warnings are tracebacks; ours are one line each
    cache = args.cache or os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "kickflight",
                                       "cflib")
    os.makedirs(cache, exist_ok=True)
    profile = load_profile(args.profile)
    params = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    config = VehicleConfig(instance=args.instance, params=params, mocap=args.mocap,
                           signing_key=load_signing_key(args.signing_key) if args.signing_key else None,
                           fence=FenceBox(profile.fence.min, profile.fence.max))  # as `hil emulate`
    stack = CflibCrazyflie(uri, home=(0.0, 0.0, params.ground_z), cache_dir=cache, timeout_s=args.timeout)
    stack.use_external_estimate(args.mocap == "zenoh")
    stopping: list[str] = []
    old = {s: signal.signal(s, lambda signum, frame: stopping.append(signal.Signals(signum).name))
           for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        vehicle = GatewayVehicle(config, stack, report=_report)
    except BaseException:
        stack.close()
        raise
    try:
        print(vehicle.announce(GATEWAY_READY) + f" crazyflie {uri}", flush=True)
        told: list[bool] = []

        def stop() -> bool:
            done = vehicle.stop_now(stopping)
            if vehicle.landing_to_stop and not told:
                told.append(True)
                sys.stderr.write(f"gateway: {stopping[0]} in flight: landing before stopping "
                                 "(a second signal stops the motors now)\n")
            return done

        timing = vehicle.run(stop)
    finally:
        vehicle.close()
        stack.close()
        for s, h in old.items():
            signal.signal(s, h)
    sys.stderr.write(f"gateway: stopped after {timing.wall_s:.1f} s; loop late p50 {timing.late_p50_ms:.3f} ms "
                     f"p99 {timing.late_p99_ms:.3f} ms; crtp setpoints sent {stack.sent}, "
                     f"high-level goTos {stack.gotos}\n")
    return 0
