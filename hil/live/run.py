"""One `hil live` run: validate, open the pose stream and the link, start the vehicle, fly live, write the run dir.

The order is `hil fly`'s (hil.fly.flight): everything a user can get wrong
first, the link open before the emulator starts, children always stopped,
the run directory always written. The live-only parts: the pose feed (zenoh,
`hil.live.feed`), the vehicle's delay per axis for the prediction and the axes
whose setpoints carry the predicted velocity and acceleration (`hil.live.pipeline.mirror_delay`,
or ``--vehicle-delay``), and the
live outputs (latency.csv; metrics.json ``live``).
"""

from __future__ import annotations

import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.options import Controller
from hil.fly.bringup import InterruptSignals, alive_check, open_link, start_children
from hil.fly.flight import FlyOptions, FlyResult, summary_table, validate
from hil.fly.outputs import FlyOutputs
from hil.fly.tap import PHASES
from hil.fly.telemetry import TelemetryWriter
from hil.live.feed import PoseFeed
from hil.live.kicks import KickDetector
from hil.live.outputs import append_report, write_live_files
from hil.live.pipeline import AnkleFilter, FilterParams, mirror_delay
from hil.live.protocol import Phase, load_protocol
from hil.live.record import FlightRows, LatencyLog
from hil.live.rules import MIRROR_ACCEL_MPS2, RuleName, make_rule
from hil.live.session import LiveSession, LiveTiming
from hil.live.stream import open_pose_session, parse_key
from hil.replay.plan import Plan
from hil.rundir.directory import RunWriter
from hil.session.landing import Interrupts
from hil.session.outcome import Outcome, Timeouts
from hil.session.scheduler import SessionClock
from safety.geofence import Geofence
from safety.profile import load_profile
from trajectories.errors import FlightAborted, InputError, parse_choice
from trajectories.files import prepare_output_dir

LIVE_FPS = 30.0  # Hz, the hold rate before the source's info says its fps


@dataclass(frozen=True)
class LiveOptions:
    """The `hil live` command line, validated."""

    vehicle: str
    pose: str  # pose/<subject>/<keypoint>
    rule: RuleName | None = None  # None: mirror, or the protocol's
    protocol: str | None = None  # FILE: phases (hil.live.protocol)
    controller: Controller = Controller.PID
    profile: str | None = None
    predict: bool = True
    vehicle_delay_s: float | None = None  # s, None: identified from the emulator for the controller
    duration_s: float | None = None
    pose_timeout_s: float = 1.0
    hover_s: float = 2.0
    instance: int = 0
    zenoh_config: str | None = None
    out: str | None = None
    view_port: int | None = None  # --view: serve the live view on 127.0.0.1:view_port (0: any free port)

    def __post_init__(self) -> None:
        if self.rule is not None and self.protocol is not None:
            raise InputError("--rule: not with --protocol (each phase names its rule)")
        if self.duration_s is not None and self.protocol is not None:
            raise InputError("--duration: not with --protocol (its phases say how long)")
        rule = RuleName.MIRROR if self.rule is None else parse_choice(RuleName, self.rule, "--rule", "rule")
        object.__setattr__(self, "rule", rule)
        object.__setattr__(self, "controller", parse_choice(Controller, self.controller, "--controller", "controller"))
        parse_key(self.pose)
        for option, v, lo, hi in (("--vehicle-delay", self.vehicle_delay_s, 0.0, 5.0),
                                  ("--duration", self.duration_s, 0.1, 86400.0),
                                  ("--pose-timeout", self.pose_timeout_s, 0.05, 60.0),
                                  ("--hover", self.hover_s, 0.0, 60.0)):
            if v is not None and not (math.isfinite(v) and lo <= v <= hi):
                raise InputError(f"{option} {v:g}: must be within {lo:g}..{hi:g}")

    def fly_options(self) -> FlyOptions:
        """Return the FlyOptions that start and reach the same vehicle (`hil fly`'s children and link)."""
        return FlyOptions(traj="-", vehicle=self.vehicle, controller=self.controller, profile=self.profile,
                          instance=self.instance, out=self.out, view_port=self.view_port)


def _delay(opts: LiveOptions, profile: Any) -> tuple[tuple[float, float], tuple[bool, bool]]:
    """Return the vehicle's delay per axis (x, z) the prediction covers, and the mirror's feedforward axes.

    ``--no-predict`` is the baseline: the filtered ankle as captured, positions alone. ``--vehicle-delay`` sets
    the delay of both axes; the feedforward axes are the controller's either way.
    """
    if not opts.predict:
        return (0.0, 0.0), (False, False)
    delay, ff = mirror_delay(profile, str(opts.controller), LIVE_FPS)
    if opts.vehicle_delay_s is not None:
        return (opts.vehicle_delay_s, opts.vehicle_delay_s), ff
    return delay, ff


def _phases(opts: LiveOptions) -> tuple[Phase, ...]:
    """Return the protocol's phases, or the one phase of ``--rule`` for ``--duration``."""
    if opts.protocol is not None:
        return load_protocol(opts.protocol)
    assert opts.rule is not None  # __post_init__ makes it mirror when not given
    return (Phase(str(opts.rule), opts.duration_s, opts.rule),)


def _session_phases(phases: tuple[Phase, ...]) -> tuple[str, ...]:
    """Return the session's phases as the view's phase line shows them: the protocol's in place of the replay."""
    k = PHASES.index("replay")
    names = tuple(dict.fromkeys(p.name for p in phases if p.name not in PHASES))  # a name once, in order
    return (*PHASES[:k], *names, *PHASES[k + 1:])


def _origin(profile: Any) -> tuple[float, float, float]:
    """Return the placement origin (m): where the vehicle hovers (the profile keeps it inside the fence's margin)."""
    o = profile.placement.origin  # a Vec3 (safety.profile.Placement)
    return (float(o[0]), float(o[1]), float(o[2]))


def _plan(origin: tuple[float, float, float]) -> Plan:
    """Return the stand-in Plan the fly session takes off to and settles on: the origin."""
    pos = np.array([origin, origin], dtype=float)
    return Plan(t=np.array([0.0, 1.0 / LIVE_FPS]), pos=pos, vel=None, acc=None, ref=pos, fps=LIVE_FPS)


def live(opts: LiveOptions, log=print) -> FlyResult:
    """Run one live session end to end; return its result."""

    fopts = opts.fly_options()

    validate(fopts)
    profile = load_profile(opts.profile)
    origin = _origin(profile)
    phases = _phases(opts)
    fence_top = Geofence.inner(profile).hi[2]
    delay, ff_axes = _delay(opts, profile)
    scale = profile.placement.scale
    mirror_ff = (scale if ff_axes[0] else 0.0, scale if ff_axes[1] else 0.0)  # lab m/s per camera-plane m/s
    subject, keypoint = parse_key(opts.pose)
    label = "protocol" if opts.protocol else str(opts.rule)
    out = Path(opts.out or f"runs/live-{subject}-{label}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}")
    created = not out.exists()
    prepare_output_dir(out, "--out")
    zsession = open_pose_session("live", opts.instance, opts.zenoh_config)
    feed = PoseFeed(zsession, subject, keypoint)
    client = open_link(fopts, out, created, None)
    vehicle = "emulated" if fopts.emulated else opts.vehicle
    plan = _plan(origin)
    outputs = _outputs(opts, out, created, client, (feed, zsession), profile, plan, f"{subject}/{keypoint}",
                       f"live {label}", _session_phases(phases), log)
    writer = outputs.tap.wrap_writer(RunWriter(out, trajectory=f"{subject}/{keypoint}",
                                               controller=str(opts.controller), mode="position", vehicle=vehicle))
    say = outputs.log
    latency = LatencyLog(out)
    interrupts = Interrupts()
    children: list = []
    session = telemetry = None
    outcome = Outcome()
    with InterruptSignals(interrupts):
        try:
            telemetry = TelemetryWriter(out / "telemetry.csv", time.monotonic())
            start_children(fopts, profile, {}, out, children, say, lambda: interrupts.count > 0)
            clock = outputs.clock = SessionClock(1.0)
            session = LiveSession(
                client, clock, plan, profile, writer=writer, interrupts=interrupts,
                telemetry=telemetry, vehicle_alive=alive_check(children[:1]), log=say,
                before_arm=outputs.read_params, timeouts=Timeouts(settle_max_s=10.0, settle_tol_m=0.01),
                feed=feed, ankle=AnkleFilter(FilterParams()), detector=KickDetector(), phases=phases,
                make_rule=lambda ph: make_rule(ph.rule, origin, fence_top, mirror_ff=mirror_ff,
                                               mirror_accel=MIRROR_ACCEL_MPS2.get(str(opts.controller), 0.0)),
                timing=LiveTiming(delay_s=delay, predict=opts.predict, pose_timeout_s=opts.pose_timeout_s,
                                  hover_s=opts.hover_s),
                rows=FlightRows(writer), latency=latency, tap=outputs.tap)
            outcome = session.run()
        except FlightAborted as exc:
            outcome = Outcome(reason=str(exc))
        except InputError:
            writer.close()
            outputs.close(None)
            outputs.stop_view(out)
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise
        finally:
            client.close()
            feed.close()
            zsession.close()
            latency.close()
            if telemetry is not None:
                telemetry.close(final=client.status())
            for ch in reversed(children):
                ch.stop()
    return _finish(opts, out, outputs, writer, session, outcome, feed, latency, (delay, ff_axes), profile)


def _outputs(opts: LiveOptions, out: Path, created: bool, client: Any, pose: tuple[PoseFeed, Any], profile: Any,
             plan: Plan, trajectory: str, mode: str, phases: tuple[str, ...], log: Any) -> FlyOutputs:
    """Return the session's observers (session.mcap, params.json, the view); a busy view port cleans up first."""
    emulated = opts.fly_options().emulated
    try:
        return FlyOutputs.open(out, client, labels={"trajectory": trajectory, "controller": str(opts.controller),
                                                    "mode": mode, "vehicle": "emulated" if emulated else opts.vehicle},
                               profile=profile, plan=plan, view_port=opts.view_port, say=log,
                               emulated_instance=opts.instance if emulated else None,
                               phases=phases)
    except InputError:  # the view's port is taken: nothing was started, no run directory is left
        client.close()
        pose[0].close()
        pose[1].close()
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def _finish(opts: LiveOptions, out: Path, outputs: FlyOutputs, writer: Any, session: Any, outcome: Outcome,
            feed: PoseFeed, latency: LatencyLog, horizon: tuple[tuple[float, float], tuple[bool, bool]],
            profile: Any) -> FlyResult:
    """Write the live files, session.mcap's end, metrics.json and the report; return the result.

    ``horizon``: `_delay`'s (delay per axis, feedforward axes)."""
    rows = []
    if session is not None:
        session.close_phase(session.clock.now() if session.clock.synced else 0.0)
        rows = write_live_files(out, session)
    outputs.close(outcome)  # the end event and session.mcap's summary, after the last phase's record
    try:
        extra = outputs.extra(_extra(opts, session, outcome, feed, latency, horizon, profile), profile)
        extra["live"]["phases"] = rows
        metrics = writer.finish(extra)
        outputs.show_result(metrics)
    finally:
        outputs.stop_view(out)
    if session is not None:
        append_report(out, session, rows, extra["live"]["latency"])
    return FlyResult(directory=out, metrics=metrics, outcome=outcome, summary=summary_table(metrics, outcome, out))


def _extra(opts: LiveOptions, session: Any, outcome: Any, feed: PoseFeed, latency: LatencyLog,
           horizon: tuple[tuple[float, float], tuple[bool, bool]], profile: Any) -> dict[str, Any]:

    delay, ff_axes = horizon
    stats = session.guard.stats if session is not None else None
    info = feed.info
    return {
        "setpoint_rate_hz": outcome.setpoint_rate_hz,
        "safety": {"clamped": int(stats.clamped) if stats else 0, "breaches": int(stats.breaches) if stats else 0,
                   "failsafe": outcome.failsafe},
        "fly": {"result": "completed" if outcome.completed else ("aborted" if outcome.armed else "not started"),
                "reason": outcome.reason, "phase": outcome.phase, "landed": outcome.landed,
                "setpoints_sent": outcome.sent, "triggers": outcome.triggers},
        "live": {
            "pose": opts.pose, "rule": None if opts.protocol else str(opts.rule), "protocol": opts.protocol,
            "predict": opts.predict,
            "vehicle_delay_s": {"x": round(delay[0], 4), "z": round(delay[1], 4)},
            "feedforward": [a for a, on in zip("xz", ff_axes, strict=True) if on],
            "feedforward_accel_mps2": MIRROR_ACCEL_MPS2.get(str(opts.controller), 0.0) if any(ff_axes) else None,
            "source": None if info is None else {"fps": info.fps, "source": info.source, "clock": str(info.clock)},
            "samples": dict(session.counts) if session is not None else {},
            "bad_payloads": feed.bad, "first_bad_payload": feed.first_error,
            "ended_by": session.ended_by if session is not None else None,
            "latency": latency.summary(),
            "kicks": len(session.detector.kicks) if session is not None else 0,
            "rewards": {o: sum(1 for r, _, _ in session.rewards if r.outcome == o)
                        for o in ("flown", "lowered", "no room", "during reward")} if session is not None else {},
        },
    }
