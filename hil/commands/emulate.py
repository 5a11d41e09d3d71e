"""`hil emulate`: run the emulated Crazyflie as a PX4 vehicle on MAVLink 2 UDP until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import math
import signal
import sys
from typing import TYPE_CHECKING

from firmware_model.options import Controller, MocapMode
from trajectories.errors import InputError, values

if TYPE_CHECKING:
    from firmware_model.px4.vehicle import Vehicle
    from hil.inputs.gains import GainsFile

ORDER = 50


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `emulate` subcommand."""
    p = sub.add_parser(
        "emulate",
        help="run the emulated Crazyflie behind MAVLink 2, as PX4 SITL (MAVSDK, MAVProxy, QGroundControl connect)",
        description=(
            "Run the emulated Crazyflie 2.x in real time (or --speed S times faster) behind MAVLink 2 on UDP with "
            "PX4 SITL's endpoints: instance N sends to 127.0.0.1:14540+N from port 14580+N (API, MAVSDK "
            "udpin://0.0.0.0:14540+N) and to 127.0.0.1:14550 from 18570+N (ground station); system id 1+N, "
            "component 1, PX4 custom modes. Prints a ready line, runs until SIGINT or SIGTERM (exit 0), then one "
            "timing line on stderr."
        ),
    )
    p.add_argument("--face", choices=("mavlink", "crtp"), default="mavlink",
                   help="mavlink (default): the PX4-like vehicle; crtp: the Crazyflie as its firmware presents itself, "
                        "CRTP only on UDP 127.0.0.1:19850+N (cflib's udp:// driver)")
    p.add_argument("--controller", default=Controller.PID.value, choices=values(Controller), metavar="CONTROLLER",
                   help=f"{', '.join(values(Controller))} (default {Controller.PID})")
    p.add_argument("--profile", metavar="LAB.toml", default=None,
                   help="lab profile: its [vehicle] table overrides the Crazyflie parameters, its [fence] (the default "
                        "profile's without one) is the vehicle's own geofence (GF_ACTION)")
    p.add_argument("--speed", type=float, default=1.0, metavar="S", help="vehicle seconds per wall second (default 1)")
    p.add_argument("--lockstep", action="store_true",
                   help="in OFFBOARD, vehicle time waits (up to 2 s of wall time) for a host whose setpoints fall "
                        "more than 0.1 s of vehicle time behind, so a busy machine slows the flight instead of "
                        "changing it (`hil fly --vehicle emulated` asks for it)")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="PX4 SITL instance: ports +N, system id 1+N (default 0)")
    p.add_argument("--mocap", choices=values(MocapMode), default=MocapMode.INTERNAL.value,
                   help="internal: the simulator's estimate; zenoh: publish the true pose on zenoh (virtual mocap) "
                        "and fly only on ODOMETRY/VISION_POSITION_ESTIMATE received over MAVLink")
    p.add_argument("--zenoh-config", metavar="FILE", default=None, help="zenoh JSON5 config for the virtual mocap")
    p.add_argument("--signing-key", metavar="FILE", default=None,
                   help="MAVLink 2 signing key (32 raw bytes or 64 hex characters): sign everything, "
                        "accept only signed")
    g = p.add_argument_group("fault injection")
    g.add_argument("--latency-ms", type=float, default=0.0, metavar="MS",
                   help="added one-way latency on every link, each direction (vehicle-time ms)")
    g.add_argument("--loss", type=float, default=0.0, metavar="P", help="fraction of datagrams dropped, each direction")
    g.add_argument("--estimate-dropout", default=None, metavar="START:DURATION",
                   help="position estimate lost from START for DURATION s of vehicle time (zenoh: no mocap frames)")
    g.add_argument("--truth-log", metavar="FILE.csv", default=None, help="write the true state (lab frame) as CSV")
    g.add_argument("--truth-rate", type=float, default=1000.0, metavar="HZ",
                   help="truth-log rows per vehicle second (default 1000)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S s of vehicle time")
    p.add_argument("--seed", type=int, default=0, help="seed of the injected noise and loss (default 0)")
    p.add_argument("--gains", metavar="GAINS.toml", default=None,
                   help="controller gains by the firmware's parameter names (`hil tune -o`): the vehicle's "
                        "parameters start with them (every controller's table)")
    p.set_defaults(func=run)


def _dropout(text: str | None) -> tuple[float, float] | None:
    from trajectories.errors import InputError

    if text is None:
        return None
    parts = text.split(":")
    try:
        start, duration = (float(parts[0]), float(parts[1])) if len(parts) == 2 else (math.nan, math.nan)
    except ValueError:
        start = duration = math.nan
    if not (math.isfinite(start) and math.isfinite(duration)):
        raise InputError(f"--estimate-dropout: expected START:DURATION in seconds, got {text!r}")
    return (start, duration)


def _geo(profile):
    from firmware_model.px4.geo import PX4_SITL_HOME, GeoOrigin

    return PX4_SITL_HOME if profile.geo.origin is None else GeoOrigin(*profile.geo.origin)


def _run_crtp(args: argparse.Namespace, params, fence, decks: tuple[str, ...]) -> int:
    from firmware_model.crtp.server import CrtpConfig, CrtpServer
    from trajectories.errors import InputError

    for flag, value, default in (("--signing-key", args.signing_key, None), ("--latency-ms", args.latency_ms, 0.0),
                                 ("--loss", args.loss, 0.0), ("--estimate-dropout", args.estimate_dropout, None),
                                 ("--truth-log", args.truth_log, None)):
        if value != default:
            raise InputError(f"{flag}: not available with --face crtp (MAVLink face only)")
    config = CrtpConfig(instance=args.instance, speed=args.speed, controller=args.controller, params=params,
                        mocap=args.mocap, zenoh_config=args.zenoh_config, duration_s=args.duration, seed=args.seed,
                        fence=fence, decks=decks)
    stopping = []
    old = {s: signal.signal(s, lambda signum, frame: stopping.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    server = CrtpServer(config)
    try:
        print(server.announce(), flush=True)
        timing = server.run(lambda: bool(stopping))
    finally:
        server.close()
        for s, h in old.items():
            signal.signal(s, h)
    sys.stderr.write(
        f"emulate: stopped after {timing.vehicle_s:.1f} s vehicle time in {timing.wall_s:.1f} s wall; loop late "
        f"p50 {timing.late_p50_ms:.3f} ms p99 {timing.late_p99_ms:.3f} ms; slips {timing.slips}; "
        f"crtp in {timing.packets_in} out {timing.packets_out}\n")
    return 0


def _set_gains(vehicle: Vehicle, gains: GainsFile) -> None:
    """Set the gains file's tables in ``vehicle``'s parameter table (what PARAM_VALUE reports); InputError if
    one is refused."""
    for controller in gains.tables:
        for name, value in gains.model_gains(controller).items():
            why = vehicle.core.params.set(name, value)
            if why is not None:
                vehicle.close()
                raise InputError(f"{gains.source}: [{controller}]: {name} = {value!r} refused: {why}")


def run(args: argparse.Namespace) -> int:
    """Run `hil emulate`; return the exit code."""
    from firmware_model.crazyflie.estimate import EstimateModel
    from firmware_model.crazyflie.params import crazyflie2
    from firmware_model.px4.geofence import FenceBox
    from firmware_model.px4.link import LinkFaults
    from firmware_model.px4.signing import load_signing_key
    from firmware_model.px4.vehicle import Vehicle, VehicleConfig
    from safety.profile import load_profile
    from trajectories.errors import InputError

    profile = load_profile(args.profile)
    params = crazyflie2().with_overrides(profile.vehicle, where=f"{profile.source}: [vehicle]")
    estimate = EstimateModel.from_mapping(profile.estimate, where=f"{profile.source}: [estimate]")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration: must be > 0, got {args.duration:g}")
    if args.lockstep and args.latency_ms:
        raise InputError("--lockstep: not with --latency-ms (the latency is counted in vehicle time: a vehicle "
                         "that waits for its host would hold the delayed datagrams too)")
    fence = FenceBox(profile.fence.min, profile.fence.max)  # the default profile's too: never without a fence
    if args.face == "crtp":
        from firmware_model.crazyflie.decks import validate_decks

        decks = validate_decks(profile.vehicle.get("decks", []), f"{profile.source}: [vehicle].decks")
        return _run_crtp(args, params, fence, decks)
    config = VehicleConfig(
        instance=args.instance, speed=args.speed, controller=args.controller, params=params, estimate=estimate,
        mocap=args.mocap,
        zenoh_config=args.zenoh_config, faults=LinkFaults(args.latency_ms / 1000.0, args.loss),
        estimate_dropout=_dropout(args.estimate_dropout), truth_log=args.truth_log, truth_rate_hz=args.truth_rate,
        signing_key=load_signing_key(args.signing_key) if args.signing_key else None,
        duration_s=args.duration, seed=args.seed, geo=_geo(profile),
        fence=fence, lockstep=args.lockstep,
    )
    stopping = []

    def on_signal(signum, frame):  # noqa: ARG001 (signal handler signature)
        stopping.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    from hil.inputs.gains import load_gains

    gains = load_gains(args.gains)
    vehicle = Vehicle(config)
    if gains is not None:
        _set_gains(vehicle, gains)
    try:
        print(vehicle.announce(), flush=True)
        timing = vehicle.run(lambda: bool(stopping))
    finally:
        vehicle.close()
        for s, h in old.items():
            signal.signal(s, h)
    cnt = [f"{link_name} in {c.messages_in} bad {c.bad_frames} badsig {c.bad_signatures}"
           for link_name, c in vehicle.counters.items()]
    sys.stderr.write(
        f"emulate: stopped after {timing.vehicle_s:.1f} s vehicle time in {timing.wall_s:.1f} s wall "
        f"(x{timing.vehicle_s / max(timing.wall_s, 1e-9):.2f}); loop late p50 {timing.late_p50_ms:.3f} ms "
        f"p99 {timing.late_p99_ms:.3f} ms max {timing.late_max_ms:.3f} ms; behind max {timing.behind_max_ms:.3f} ms; "
        f"slips {timing.slips}; busy {100.0 * timing.busy:.1f}%; {'; '.join(cnt)}\n")
    if vehicle.lockstep is not None:
        sys.stderr.write(f"emulate: lockstep waited {vehicle.lockstep.waits} times for the host's setpoints, "
                         f"{vehicle.lockstep.stood_s:.2f} s of wall time in all\n")
    return 0
