"""`hil bridge`: motion capture -> zenoh -> Kalman filter -> MAVLink to the vehicle + zenoh state.

    hil bridge [--source zenoh|motioncapture] [--system optitrack|vicon|qualisys|vrpn|mock]
               [--host H] [--body NAME] [--instance N] [--vehicle MAVLINK_URL] [--zenoh-config FILE]

``--source zenoh`` (default) filters poses already on ``mocap/<body>/pose``
(the emulator's virtual mocap, or a mocap PC elsewhere on the zenoh fabric);
``--source motioncapture`` also reads a real system through the
``motioncapture`` package and publishes its poses there first (with
``--publish-only``, only that: a mocap PC on a zenohd fabric). Prints
``bridge: ready body <body> -> <url>`` on stdout when running; stops cleanly
on Ctrl-C or SIGTERM (exit 0) with a one-line summary on stderr.
"""

from __future__ import annotations

import argparse
import re
import sys

from firmware_model.wire.pose import PoseFormat, pose_key
from firmware_model.wire.ready import BRIDGE_READY
from hil.stop_signal import StopSignal

ORDER = 60
_ENDPOINT = re.compile(r"[a-z]+/\S+:\d+")  # a zenoh locator: protocol/host:port


def _triple(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"need X,Y,Z in metres, got {text!r}") from None
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"need X,Y,Z in metres, got {text!r}")
    return parts


def register(sub) -> None:
    """Add the `bridge` subcommand to ``sub``."""
    p = sub.add_parser(
        "bridge",
        help="filter motion capture (zenoh or a mocap system) and send it to a vehicle over MAVLink",
        description="Subscribe to mocap/<body>/pose on zenoh (or read a motion-capture system and publish "
        "there), run a Kalman filter with outlier gating and dropout handling, send ODOMETRY (or "
        "VISION_POSITION_ESTIMATE) in NED to the vehicle, and publish kickflight/<vehicle>/state.",
    )
    p.add_argument("--source", choices=("zenoh", "motioncapture"), default="zenoh",
                   help="where poses come from (default zenoh: mocap/<body>/pose published by someone else)")
    p.add_argument("--system", choices=("optitrack", "vicon", "qualisys", "vrpn", "mock"),
                   help="motion-capture system for --source motioncapture")
    p.add_argument("--host", help="mocap server hostname or IP (--source motioncapture)")
    p.add_argument("--body", help="rigid-body name (default cf<1+N>)")
    p.add_argument("--instance", type=int, default=0,
                   help="vehicle instance N (default 0): udpout:127.0.0.1:14580+N, sysid 1+N")
    p.add_argument("--vehicle", metavar="MAVLINK_URL",
                   help="pymavlink URL of the vehicle (default udpout:127.0.0.1:14580+N)")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help="zenoh JSON5 configuration (default: a loopback-only peer on instance N's rendezvous ports, no "
                        "scouting)")
    p.add_argument("--message", choices=("odometry", "vision"), default="odometry",
                   help="ODOMETRY (default) or VISION_POSITION_ESTIMATE")
    p.add_argument("--sysid", type=int, help="MAVLink system id to send as (default the vehicle's, 1+N)")
    p.add_argument("--vehicle-name", help="<vehicle> in kickflight/<vehicle>/state (default: the body name)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="sample-clock seconds per wall second (the emulator's --speed)")
    p.add_argument("--noise-m", type=float, default=0.0005, help="mocap position noise, std per axis (m)")
    p.add_argument("--accel-psd", type=float, default=5.0, help="filter white-acceleration density (m^2/s^3)")
    p.add_argument("--lost-after", type=float, default=0.2, metavar="S",
                   help="declare the track lost after S s without an accepted sample (profile mocap_timeout_s)")
    p.add_argument("--dispatch", choices=("callback", "thread"), default="callback",
                   help="process samples on zenoh's callback thread (default) or hand them to a worker")
    p.add_argument("--publish-only", action="store_true",
                   help="with --source motioncapture: only publish raw poses on zenoh (a mocap PC), "
                        "no filter or MAVLink")
    p.add_argument("--via-router", metavar="ENDPOINT",
                   help="join the lab's zenoh fabric as a client of the router at ENDPOINT (e.g. "
                   "tls/192.168.1.10:7447); TLS and access control still come from --zenoh-config")
    p.add_argument("--as-router", action="store_true",
                   help="run the lab's zenoh router (zenoh's router mode) on --zenoh-config's listen endpoints, "
                   "with its TLS and access control, and nothing else")
    p.add_argument("--pose-format", choices=[f.value for f in PoseFormat], default=PoseFormat.JSON.value,
                   help="with --source motioncapture: publish JSON on mocap/<body>/pose (default), the 72-byte "
                   "binary pose on mocap/<body>/pose/bin, or every body of each frame on mocap/frame/bin "
                   "(the bridge always takes all three)")
    p.add_argument("--mock-pose", type=_triple, default=(0.0, 0.0, 0.0), metavar="X,Y,Z",
                   help="where --system mock places the body (m, default 0,0,0)")
    p.add_argument("--mock-rate", type=float, default=100.0, help="--system mock frame rate (Hz, default 100)")
    p.add_argument("--signing-key", metavar="FILE", default=None,
                   help="sign what goes to the vehicle with this MAVLink 2 key (32 raw bytes or 64 hex characters)")
    p.set_defaults(func=run)


def _check_options(args) -> None:
    """Raise InputError naming the first option that is out of range or does not fit the others."""
    from firmware_model.wire.ports import MAX_INSTANCE
    from trajectories.errors import InputError

    n = args.instance
    if not 0 <= n <= MAX_INSTANCE:
        raise InputError(f"--instance: must be in 0..{MAX_INSTANCE}, got {n}")
    body = args.body or f"cf{1 + n}"
    if "/" in body or any(c in body for c in "*$?# "):
        raise InputError(f"--body: {body!r} is not a valid zenoh key chunk")
    if args.source == "motioncapture" and not args.system:
        raise InputError("--system: required with --source motioncapture")
    if args.source == "zenoh" and args.system:
        raise InputError("--system: only with --source motioncapture")
    if args.source == "motioncapture" and args.system != "mock" and not args.host:
        raise InputError(f"--host: required with --system {args.system}")
    if args.publish_only and args.source != "motioncapture":
        raise InputError("--publish-only: only with --source motioncapture")
    if args.via_router is not None and not _ENDPOINT.fullmatch(args.via_router):
        raise InputError(f"--via-router: {args.via_router!r}: need a zenoh endpoint such as tls/192.168.1.10:7447")


def run(args) -> int:
    """Run the bridge until SIGINT/SIGTERM; return 0."""
    from firmware_model.px4.signing import load_signing_key
    from firmware_model.wire.ports import ports
    from firmware_model.wire.zenoh_session import default_endpoints, open_session
    from mocap_bridge.bridge import Bridge, Route
    from mocap_bridge.sources import MotionCaptureSource, mock_spec
    from mocap_bridge.track import FilterConfig
    from trajectories.errors import FlightAborted

    _check_options(args)
    if args.as_router:
        return _run_router(args)
    n = args.instance
    body = args.body or f"cf{1 + n}"
    url = args.vehicle or ports(n).vehicle_url
    key = load_signing_key(args.signing_key) if args.signing_key else None
    config = FilterConfig(noise_m=args.noise_m, accel_psd=args.accel_psd, lost_after_s=args.lost_after)
    route = Route(body, url, sysid=args.sysid if args.sysid is not None else 1 + n,
                  vehicle_name=args.vehicle_name or "")

    if args.via_router:
        session = open_session(args.zenoh_config, connect=[args.via_router], mode="client")
    else:  # without a file: loopback rendezvous ports of instance N, no scouting (wire/zenoh_session.py)
        session = open_session(args.zenoh_config, **({} if args.zenoh_config else default_endpoints("bridge", n)))
    bridge = source = None
    ready = False
    stop = StopSignal()
    try:
        if args.source == "motioncapture":
            options = mock_spec(body, args.mock_pose, args.mock_rate) if args.system == "mock" else None
            # the SDKs' connect blocks in C holding the GIL (OptiTrack and Vicon retry for ever on a wrong
            # host), so no Python signal handler could run: Ctrl-C / SIGTERM keep their default, killing action
            sys.stderr.write(f"bridge: connecting to {args.system} at {args.host or 'mock'}\n")
            stop.default()
            source = MotionCaptureSource(args.system, args.host, body, session, options,
                                         fmt=PoseFormat(args.pose_format))
        stop.install()
        if not args.publish_only:
            bridge = Bridge(session, [route], config=config, message=args.message, speed=args.speed,
                            dispatch=args.dispatch, signing_key=key).start()
        if source is not None:
            source.start()
        target = f"zenoh {pose_key(body, PoseFormat(args.pose_format))}" if args.publish_only else url
        sys.stdout.write(f"{BRIDGE_READY} body {body} -> {target}\n")
        sys.stdout.flush()
        ready = True
        while not stop.wait(0.5):
            if source is not None and source.error:
                raise FlightAborted(f"--system {args.system}: mocap source stopped: {source.error}")
    finally:
        stop.restore()
        if source is not None:
            source.stop()
        stats = bridge.stats().get(body) if bridge is not None and ready else None
        if bridge is not None:
            bridge.stop()
        session.close()
        if source is not None and args.publish_only:
            sys.stderr.write(f"bridge: stopped: {body} published {source.published} of {source.frames} frames\n")
        if stats is not None:
            sys.stderr.write(
                f"bridge: stopped: {body} received {stats.received}, sent {stats.sent} (coasted {stats.coasted}), "
                f"rejected {stats.rejected}, malformed {stats.malformed}, stale {stats.stale}, "
                f"tracks {stats.tracks}, lost {stats.lost}\n"
            )
    return 0


def _run_router(args) -> int:
    """Run a zenoh router with ``--zenoh-config`` until SIGINT/SIGTERM; return 0."""
    from firmware_model.wire.zenoh_session import open_session
    from trajectories.errors import InputError

    conflicting = [name for name, on in (("--source motioncapture", args.source == "motioncapture"),
                                         ("--via-router", args.via_router), ("--publish-only", args.publish_only))
                   if on]
    if conflicting:
        raise InputError(f"--as-router: not with {conflicting[0]} (a router only routes)")
    if not args.zenoh_config:
        raise InputError("--as-router: needs --zenoh-config (the router's listen endpoints, TLS and access control)")
    session = open_session(args.zenoh_config, mode="router")
    try:
        with StopSignal() as stop:
            sys.stdout.write(f"{BRIDGE_READY} zenoh router {session.info.zid()}\n")
            sys.stdout.flush()
            stop.wait()
    finally:
        session.close()
    sys.stderr.write("bridge: stopped: zenoh router\n")
    return 0
