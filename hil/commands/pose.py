"""`hil pose replay TRAJ` / `hil pose video FILE`: pose stream sources (docs/CONTRACT.md, "Pose stream")."""

from __future__ import annotations

import argparse
import signal
import sys
from typing import Any, Callable

ORDER = 74


def _stream_options(p: argparse.ArgumentParser) -> None:
    """Add what every source shares: the key, the wait for a subscriber, where zenoh listens."""
    p.add_argument("--key", default="pose/infant1/ankle_left", metavar="pose/SUBJECT/KEYPOINT",
                   help="the sample key (default pose/infant1/ankle_left)")
    p.add_argument("--wait-subscriber", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds for a subscriber before the first frame (default: start at once)")
    p.add_argument("--instance", type=int, default=0, metavar="N",
                   help="listen on tcp/127.0.0.1:17300+N (without --zenoh-config; default 0)")
    p.add_argument("--zenoh-config", default=None, metavar="FILE", help="zenoh JSON5 config of the source's session")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the `pose` subcommand and its sources."""
    p = sub.add_parser("pose", help="pose stream sources for `hil live` (a replayed trial, a tracked marker)",
                       description="Publish a pose stream on zenoh: pose/<subject>/<keypoint> and pose/<subject>/info.")
    sources = p.add_subparsers(dest="source", metavar="SOURCE", parser_class=type(p))
    sources.required = True
    r = sources.add_parser(
        "replay", help="publish a trial as a camera would",
        description=("Publish TRAJ frame by frame in real time, as a camera and pose estimator would: at FPS, each "
                     "frame LATENCY after its capture (with JITTER), some dropped, some of low confidence, some "
                     "jumping (outliers); all seeded. Ends with an info record of state \"end\". Exit 0 done, "
                     "1 interrupted or no subscriber in time, 2 bad input."))
    r.add_argument("traj", metavar="TRAJ", help="bundled trial id (e.g. S2-T4) or a trajectory CSV file")
    r.add_argument("--fps", type=float, default=None, help="camera frame rate (default: the trial's)")
    r.add_argument("--latency-ms", type=float, default=30.0, help="mean capture-to-publish latency (default 30)")
    r.add_argument("--jitter-ms", type=float, default=3.0, help="standard deviation of the latency (default 3)")
    r.add_argument("--drop", type=float, default=0.0, help="probability a frame is dropped")
    r.add_argument("--low-confidence", type=float, default=0.0, help="probability a frame has a low confidence")
    r.add_argument("--outliers", type=float, default=0.0, help="probability a frame's position jumps")
    r.add_argument("--outlier-m", type=float, default=0.15, help="size of an outlier jump, m (default 0.15)")
    r.add_argument("--dropout", default=None, metavar="START:DURATION", help="publish nothing in this span (s)")
    r.add_argument("--repeat", type=int, default=1, help="play the trial N times back to back (default 1)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--truth", default=None, metavar="FILE.csv",
                   help="write every frame (published or not) with its true position and kind")
    _stream_options(r)
    r.set_defaults(func=run_replay)
    v = sources.add_parser(
        "video", help="track an ArUco marker in a video file or camera",
        description=("Track ArUco marker ID (e.g. on the infant's sock) in FILE or /dev/videoN with OpenCV and "
                     "publish its centre in metres (the marker's known size gives the scale) on the pose stream, "
                     "one sample per frame in which it is seen. A file is paced at its frame rate. Prints the "
                     "per-frame detection time. Exit 0 done, 1 interrupted, 2 bad input."))
    v.add_argument("source", metavar="FILE|/dev/videoN", help="a video file or a V4L2 camera")
    v.add_argument("--marker", required=True, metavar="aruco:ID", help="the marker to track, e.g. aruco:7")
    v.add_argument("--marker-size", type=float, required=True, metavar="M", help="side of the marker's square, m")
    v.add_argument("--dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary (default DICT_4X4_50)")
    v.add_argument("--fps", type=float, default=None, help="frame rate (default: the file's)")
    v.add_argument("--no-pace", action="store_true", help="a file as fast as it decodes (not at its frame rate)")
    v.add_argument("--log", default=None, metavar="FILE.csv", help="write every frame's detection and its time")
    _stream_options(v)
    v.set_defaults(func=run_video)


def _publishing(args: argparse.Namespace, ready: str, body: Callable[[Any, Callable[[], bool]], str]) -> int:
    """Open the source's session, wait for a subscriber if asked, run ``body(session, stopped)``; exit code.

    SIGINT/SIGTERM stop the source (its end record still goes out); ``body`` returns the closing line.
    """
    from hil.live.replay_source import wait_for_subscriber
    from hil.live.stream import open_pose_session, parse_key
    from trajectories.errors import FlightAborted

    subject, keypoint = parse_key(args.key, "--key")
    stopped: list[str] = []
    old = {s: signal.signal(s, lambda n, f: stopped.append(signal.Signals(n).name))
           for s in (signal.SIGINT, signal.SIGTERM)}
    session = open_pose_session("source", args.instance, args.zenoh_config)
    try:
        print(f"pose: ready, {args.key} {ready}", file=sys.stderr, flush=True)
        if args.wait_subscriber > 0 and not wait_for_subscriber(session, subject, keypoint, args.wait_subscriber,
                                                                lambda: bool(stopped)):
            raise FlightAborted(f"--wait-subscriber: nobody subscribed to {args.key} within {args.wait_subscriber:g} s")
        line = body(session, lambda: bool(stopped))
    finally:
        session.close()
        for s, h in old.items():
            signal.signal(s, h)
    print(f"pose: {line}", file=sys.stderr, flush=True)
    if stopped:
        raise FlightAborted(f"interrupted by {stopped[0]}")
    return 0


def run_replay(args: argparse.Namespace) -> int:
    """Run `hil pose replay`; return the exit code."""
    import time

    from hil.live.replay_source import ReplayOptions, parse_span, plan_frames, publish_plan, write_truth
    from hil.live.stream import parse_key
    from trajectories import load_trajectory

    subject, keypoint = parse_key(args.key, "--key")
    opts = ReplayOptions(fps=args.fps, latency_s=args.latency_ms / 1000.0, jitter_s=args.jitter_ms / 1000.0,
                         drop=args.drop, low_confidence=args.low_confidence, outliers=args.outliers,
                         outlier_m=args.outlier_m, repeat=args.repeat, seed=args.seed,
                         dropout=None if args.dropout is None else parse_span(args.dropout, "--dropout"))
    traj = load_trajectory(args.traj)
    plan = plan_frames(traj, opts)

    def body(session: Any, stopped: Callable[[], bool]) -> str:
        t0 = time.monotonic()
        c = publish_plan(session, subject, keypoint, plan, f"hil pose replay {traj.id}", t0=t0, stop=stopped)
        if args.truth:  # after the stream: writing 20,000 rows first would hold the first frame back
            write_truth(args.truth, plan, t0)
        return f"published {c.published} frames, dropped {c.dropped}, latest {c.late_ms_max:.1f} ms behind plan"

    return _publishing(args, f"from {traj.id} at {plan.fps:g} fps ({plan.n} frames)", body)


def run_video(args: argparse.Namespace) -> int:
    """Run `hil pose video`; return the exit code."""
    import cv2  # OpenCV: only this source needs it

    from hil.live.stream import parse_key
    from hil.live.video_source import open_capture, parse_marker, publish_track, track
    from trajectories.errors import InputError

    subject, keypoint = parse_key(args.key, "--key")
    spec = parse_marker(args.marker, args.marker_size, args.dictionary)
    if args.fps is not None and not 1.0 <= args.fps <= 1000.0:
        raise InputError(f"--fps {args.fps:g}: must be within 1..1000")
    cap = open_capture(args.source)
    fps = args.fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
    cap.release()

    def body(session: Any, stopped: Callable[[], bool]) -> str:
        frames = track(args.source, spec, fps=fps, pace=not args.no_pace, stop=stopped)
        return publish_track(session, subject, keypoint, frames, f"hil pose video {args.source} {args.marker}",
                             fps, args.log).summary()

    return _publishing(args, f"from {args.source} ({args.marker}, {args.marker_size:g} m) at {fps:g} fps", body)
