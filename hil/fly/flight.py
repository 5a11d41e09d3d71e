"""One `hil fly` run: safety check, children, MAVLink link, recorders, the session, the run directory.

Order matters and is the point of this module:

1. everything a user can get wrong is validated first (trajectory, profile,
   controller, URL, key) and the safety check runs before anything starts:
   a refusal is exit 3 with no vehicle started, let alone armed;
2. the host link is opened (the udpin port bound) before the emulator
   starts, so its first heartbeat is not lost, and ``session.tlog`` records
   from the very first byte;
3. children (emulator, then bridge) are started and always stopped, on
   every exit path, and every recorder is closed and the run directory
   written even when the flight failed (a partial run directory is valid).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from firmware_model.options import Controller, MocapMode, StreamMode
from firmware_model.px4.signing import load_signing_key
from firmware_model.wire.ports import MAX_INSTANCE, ports
from firmware_model.wire.vehicle_url import VehicleKind, VehicleTarget, parse_vehicle
from hil.batch.simulate import envelope_check, vehicle_params
from hil.fly.bringup import InterruptSignals, alive_check, open_link, start_children
from hil.fly.mocap_feed import MocapFeed, write_configs
from hil.fly.outputs import FlyOutputs
from hil.fly.progress import Progress
from hil.fly.telemetry import TelemetryWriter
from hil.fly.tracking import tracking_metrics, tracking_plan, tracking_setup, watched
from hil.inputs.gains import gains_of
from hil.replay.plan import fence_problem
from hil.rundir.directory import RunWriter
from hil.session.landing import Interrupts
from hil.session.outcome import Outcome
from hil.session.scheduler import SessionClock
from hil.session.session import Session
from safety.profile import load_profile
from trajectories import load_trajectory
from trajectories.errors import FlightAborted, InputError, SafetyRefusal, parse_choice
from trajectories.files import prepare_output_dir

MAX_GOTO_EVERY = 15  # frames: 2 Hz at 30 fps, PX4's slowest offboard stream (COM_OF_LOSS_T 1 s with margin)

if TYPE_CHECKING:
    from hil.inputs.correction import Correction
    from hil.replay.plan import Plan
    from hil.rundir.directory import Metrics
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory

NOT_STARTED = "not started"  # metrics.json fly.result of a run that never armed: nothing to score


@dataclass(frozen=True)
class FlyOptions:
    """The `hil fly` command line, validated."""

    traj: str
    vehicle: str  # what --vehicle says: "emulated", a pymavlink URL, crazyflie:... (``wire.vehicle_url``)
    controller: Controller = Controller.PID
    profile: str | None = None
    feedforward: bool = False
    speed: float = 1.0
    instance: int = 0
    mocap: MocapMode = MocapMode.INTERNAL
    out: str | None = None
    signing_key: str | None = None
    zenoh_config: str | None = None  # the host's zenoh session (--mocap zenoh, real vehicle)
    gains: str | None = None  # GAINS.toml: written to the vehicle over PARAM_SET before preflight
    correction: str | None = None  # CORRECTION.csv from `hil learn` (learned mode: feedforward + correction)
    lag_switch: float | None = None  # s: switch controller when the windowed DTW lag exceeds this (None: never)
    response_from: str | None = None  # a run directory of this vehicle: its identified response replaces the emulator's
    view_port: int | None = None  # --view: serve the live view on 127.0.0.1:view_port (0: any free port)
    stream: StreamMode = StreamMode.SETPOINT  # --stream: low-level setpoints, or high-level goTos (a Crazyflie)
    goto_every: int = 1  # --goto-every N: with --stream goto, a goTo every N frames, N frame periods long

    def __post_init__(self) -> None:
        object.__setattr__(self, "stream", parse_choice(StreamMode, self.stream, "--stream", "stream mode"))
        object.__setattr__(self, "controller", parse_choice(Controller, self.controller, "--controller", "controller"))
        object.__setattr__(self, "mocap", parse_choice(MocapMode, self.mocap, "--mocap", "mocap mode"))

    @property
    def target(self) -> VehicleTarget:
        """The parsed --vehicle (InputError naming it when malformed)."""
        return parse_vehicle(self.vehicle)

    @property
    def emulated(self) -> bool:
        """True when `hil fly` starts and stops the vehicle itself."""
        return self.target.starts_children

    @property
    def url(self) -> str:
        """The pymavlink URL the host listens on or connects to."""
        t = self.target
        return t.url if t.kind is VehicleKind.MAVLINK and t.url else ports(self.instance).host_url


def validate(opts: FlyOptions) -> None:
    """Raise InputError naming the option for anything malformed."""
    if not (math.isfinite(opts.speed) and 0.0 < opts.speed <= 50.0):
        raise InputError(f"--speed {opts.speed:g}: must be > 0 and <= 50")
    if not 0 <= opts.instance <= MAX_INSTANCE:
        raise InputError(f"--instance {opts.instance}: must be within 0..{MAX_INSTANCE} (UDP ports 14540+N)")
    target = opts.target
    if target.kind in (VehicleKind.CRAZYFLIE, VehicleKind.CRAZYFLIE_EMULATED) and opts.speed != 1.0:
        raise InputError(f"--speed: not with --vehicle {opts.vehicle} (the gateway flies in real time)")
    if opts.zenoh_config is not None and opts.mocap != "zenoh":
        raise InputError("--zenoh-config: only with --mocap zenoh")
    if opts.zenoh_config is not None and opts.emulated:
        raise InputError("--zenoh-config: with --vehicle emulated, fly lays out its own loopback fabric for "
                         "its children; give a config with a real vehicle (and run the bridge with its own)")
    if not opts.emulated and opts.speed != 1.0:
        raise InputError("--speed: only for --vehicle emulated (a real vehicle flies in real time)")
    _validate_stream(opts, target.kind)
    if opts.lag_switch is not None:
        if not (math.isfinite(opts.lag_switch) and 0.0 < opts.lag_switch <= 5.0):
            raise InputError(f"--lag-switch {opts.lag_switch:g}: must be > 0 and <= 5 s")
        if not opts.emulated:
            raise InputError(f"--lag-switch: --vehicle {opts.vehicle} cannot switch controllers in flight "
                             f"(no CF_CONTROLLER parameter; only --vehicle emulated can)")


def _validate_stream(opts: FlyOptions, kind: VehicleKind) -> None:
    """Raise InputError for a --stream/--goto-every the vehicle or the other options cannot fly."""
    if not 1 <= opts.goto_every <= MAX_GOTO_EVERY:
        raise InputError(f"--goto-every {opts.goto_every}: must be within 1..{MAX_GOTO_EVERY} frames")
    if opts.stream is StreamMode.SETPOINT:
        if opts.goto_every != 1:
            raise InputError("--goto-every: only with --stream goto")
        return
    if kind not in (VehicleKind.CRAZYFLIE, VehicleKind.CRAZYFLIE_EMULATED):
        raise InputError(f"--stream goto: --vehicle {opts.vehicle} has no high-level commander (goTo is the "
                         f"Crazyflie's: use crazyflie:URI or crazyflie:emulated)")
    if opts.feedforward:
        raise InputError("--stream goto: not with --feedforward or --correction (a goTo carries a position only)")


def safety_check(traj: Any, profile: Any) -> Any:
    """Return the envelope CheckReport of ``traj``; SafetyRefusal (exit 3) naming the violation."""

    report = envelope_check(traj, profile)
    if report.violations:
        raise SafetyRefusal(report.refusal_summary() + " (nothing was started or armed)")
    return report


def default_out(trajectory_id: str, controller: str, feedforward: bool) -> str:
    """Return the default run directory under runs/."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return f"runs/{trajectory_id}-{controller}{'-ff' if feedforward else ''}-fly-{stamp}"


@dataclass
class FlyResult:
    """What a finished (or aborted) fly run produced."""

    directory: Path
    metrics: Metrics  # hil.rundir.directory.Metrics
    outcome: Outcome  # hil.session.outcome.Outcome
    summary: str


def _prepare(opts: FlyOptions) -> tuple[Trajectory, LabProfile, bytes | None, Plan, Correction | None]:
    """Validate everything a user can get wrong and run the safety check; return (traj, profile, key, plan,
    correction)."""
    validate(opts)
    traj = load_trajectory(opts.traj)
    profile = load_profile(opts.profile)
    vehicle_params(profile)  # [vehicle] errors (exit 2) before the safety check
    key = None
    if opts.signing_key:
        key = load_signing_key(opts.signing_key)
    safety_check(traj, profile)

    gains_of(opts.gains, opts.controller)  # a bad GAINS.toml is refused (exit 2) before anything starts

    plan, correction = tracking_plan(opts, traj, profile)

    why = fence_problem(plan, profile, "" if correction is None else f"the correction {correction.source}")
    if why is not None:  # the takeoff target and every setpoint inside the fence, before anything starts
        raise SafetyRefusal(f"{why}: refused before arming")
    return traj, profile, key, plan, correction


def fly(opts: FlyOptions, log=print) -> FlyResult:
    """Run one fly session end to end; return its result (FlightAborted only before the run directory exists)."""

    traj, profile, key, plan, correction = _prepare(opts)
    out = Path(opts.out or default_out(traj.id, opts.controller, opts.feedforward))
    created = not out.exists()
    prepare_output_dir(out, "--out")  # exists, or made, and writable: else exit 2 before anything flies
    client = open_link(opts, out, created, key)

    lag_monitor = tracking_setup(opts, plan, correction, out)
    progress = Progress(plan.duration)
    outputs = FlyOutputs.for_fly(opts, out, created, client, traj, profile, plan, progress.line)
    writer = outputs.tap.wrap_writer(RunWriter(out, trajectory=traj, controller=opts.controller, mode=plan.mode,
                                                   vehicle="emulated" if opts.target.kind is VehicleKind.EMULATED
                                                    else opts.vehicle))
    say = outputs.log
    interrupts = Interrupts()
    scratch = tempfile.TemporaryDirectory(prefix="kickflight-fly-")  # zenoh configs of the children
    children: list = []
    telemetry = mocap_feed = outcome = session = None
    write_failed = outputs.write_check(out, lambda: client.tlog_error, lambda: writer.error,
                                       lambda: telemetry.error if telemetry is not None else None)
    with InterruptSignals(interrupts):
        try:
            telemetry = TelemetryWriter(out / "telemetry.csv", time.monotonic())
            configs: dict[str, str] = {}
            if opts.mocap == "zenoh":
                if opts.emulated:
                    configs = write_configs(Path(scratch.name), opts.instance)
                mocap_feed = MocapFeed(configs.get("host", opts.zenoh_config), opts.instance,
                                       outputs.tap.tee(telemetry))
                outputs.publish_setpoints(mocap_feed.session, f"cf{1 + opts.instance}", configs)
            start_children(opts, profile, configs, out, children, say, lambda: interrupts.count > 0)
            clock = outputs.clock = SessionClock(opts.speed)  # events in session.mcap carry vehicle time
            session = Session(
                client, clock, plan, profile, writer=watched(writer, lag_monitor, client, say), interrupts=interrupts,
                measurement=mocap_feed, require_vision=opts.mocap == "zenoh", telemetry=telemetry,
                progress=progress.update, vehicle_alive=alive_check(children[:1]),
                helpers_alive=_helpers_check(children[1:], write_failed), log=say, before_arm=outputs.read_params,
                gains=gains_of(opts.gains, opts.controller),
                goto_every=opts.goto_every if opts.stream is StreamMode.GOTO else None)
            if mocap_feed is not None:
                mocap_feed.clock = clock
                mocap_feed.listener = session.on_mocap
            outcome = session.run()
        except FlightAborted as exc:
            # before the session could start (a child that never became ready, an interrupt while waiting)
            outcome = Outcome(reason=str(exc))
        except InputError:
            # a bad option only the children or zenoh could see (a busy port): no run directory is left
            writer.close()
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise
        finally:
            client.close()
            outputs.close(outcome)  # the end event, session.mcap's summary, the setpoint key (before zenoh)
            if mocap_feed is not None:
                mocap_feed.close()
            if telemetry is not None:
                telemetry.close(final=client.status())
            for ch in reversed(children):
                ch.stop()
            scratch.cleanup()
    metrics = _finish_run(out, outputs, writer, outcome, write_failed,
                          lambda: {**outputs.extra(_extra_metrics(opts, session, outcome, client), profile),
                                   **tracking_metrics(plan, writer, lag_monitor, outcome.asked)})
    return FlyResult(directory=out, metrics=metrics, outcome=outcome, summary=summary_table(metrics, outcome, out))


def _finish_run(out: Path, outputs: Any, writer: Any, outcome: Any, write_failed: Any, extra: Any) -> Any:
    """Write params.json, metrics.json, the report and plots; return the Metrics (FlightAborted if the disk fails)."""
    try:
        metrics = writer.finish(extra())
        outputs.show_result(metrics)
        return metrics
    except OSError as exc:  # the disk filled (or failed) after the flight: what was written stays
        raise _unwritten(out, outcome, write_failed() or f"cannot write the run directory {out} "
                         f"({Path(exc.filename or '').name or 'its files'}: {exc.strerror or exc})") from None
    finally:
        outputs.stop_view(out)  # after the flight's last record; the summary is printed next


def _helpers_check(helpers: list, write_failed: Any) -> Any:
    """Return the session's helpers check: a helper process gone, or the run directory no longer writable."""
    helper_gone = alive_check(helpers)
    return lambda: helper_gone() or write_failed()


def _unwritten(out: Path, outcome: Any, why: str) -> FlightAborted:
    """Return the error of a run whose directory could not be finished: how the flight ended, and ``why``."""
    if outcome is None or not outcome.armed:
        ended = "nothing flew"
    elif outcome.completed:
        ended = "the flight completed"
    else:
        ended = f"the flight was aborted ({outcome.reason})" if why not in (outcome.reason or "") else \
            "the flight was aborted"
    landed = "; the vehicle landed" if outcome is not None and (outcome.landed or outcome.disarmed) else ""
    return FlightAborted(f"{why}: {ended}{landed}; metrics.json and the report are missing, the files written "
                         f"before it stay in {out}")


def _extra_metrics(opts: FlyOptions, session: Any, outcome: Any, client: Any) -> dict[str, Any]:
    stats = session.guard.stats if session is not None else None
    jitter = outcome.jitter
    return {
        "setpoint_rate_hz": outcome.setpoint_rate_hz,
        "send_jitter_ms": jitter.as_metrics() if jitter is not None and jitter.n else None,
        "safety": {"clamped": int(stats.clamped) if stats else 0, "breaches": int(stats.breaches) if stats else 0,
                   "failsafe": outcome.failsafe},
        "fly": {
            "result": "completed" if outcome.completed else ("aborted" if outcome.armed else NOT_STARTED),
            "reason": outcome.reason,
            "phase": outcome.phase,
            "speed": opts.speed,
            # --stream: the command path (setpoint, or goTo every N frames over N frame periods)
            "stream": opts.stream.value,
            "goto_every": opts.goto_every if opts.stream is StreamMode.GOTO else None,
            "measured": "mocap" if opts.mocap == "zenoh" else "vehicle",  # flight.csv x,y,z source
            "clock": ("vehicle" if session.clock.follow else "real time") if session is not None else None,
            "setpoints_sent": outcome.sent,
            "start_error_m": None if outcome.start_error_m is None else round(outcome.start_error_m, 4),
            # the replay's SET_POSITION_TARGET_LOCAL_NED.time_boot_ms range: finds it in session.tlog
            "replay_time_boot_ms": [outcome.replay_boot_ms[0], outcome.replay_boot_ms[-1]]
            if outcome.replay_boot_ms else None,
            "landed": outcome.landed,
            "lost": outcome.lost,
            "triggers": outcome.triggers,
            "messages": {"sent": client.sent, "received": client.received},
            "recorder_error": client.listener_error,  # a telemetry recorder that failed mid-flight, if any
        },
    }


def summary_table(metrics: Metrics, outcome: Outcome, out: Path) -> str:
    """Return the end-of-flight table (scores, timing, safety, where the report is)."""
    m = metrics

    def f(v: Any, scale: float = 1.0, fmt: str = ".3f") -> str:
        return "n/a" if v is None else format(v * scale, fmt)

    j = m.send_jitter_ms or {}
    s = m.safety
    fs = s.get("failsafe")
    if (m.extra.get("fly") or {}).get("result") == NOT_STARTED:
        return f"{m.trajectory} {m.controller}: NOT STARTED: {outcome.reason}\nrun directory: {out} (logs only)"
    fly = m.extra.get("fly") or {}
    path = f"goto every {fly['goto_every']}" if fly.get("stream") == StreamMode.GOTO else m.mode
    lines = [
        f"{m.trajectory} {m.controller} ({path}, {m.vehicle}): "
        f"{'completed' if outcome.completed else 'ABORTED: ' + str(outcome.reason)}",
        f"{'axis':<5} {'MSE [1e-3 m^2]':>15} {'DTW [m]':>9} {'lag [s]':>8}",
    ]
    for a in ("x", "y", "z") if "y" in m.mse else ("x", "z"):  # y: a 3D run
        lines.append(f"{a:<5} {f(m.mse[a], 1e3):>15} {f(m.dtw[a]):>9} {f(m.lag_s[a]):>8}")
    lines += [
        f"setpoints {m.samples} over {m.duration_s:.2f} s at {f(m.setpoint_rate_hz, fmt='.2f')} Hz; "
        f"send jitter p50 {f(j.get('p50'))} ms, p99 {f(j.get('p99'))} ms, max {f(j.get('max'))} ms",
        f"guard: {s.get('clamped', 0)} clamped, {s.get('breaches', 0)} breaches; failsafe: "
        f"{'none' if not fs else str(fs.get('cause')) + ' -> ' + str(fs.get('action'))}",
        f"run directory: {out} (report: {out / 'report.md'})",
    ]
    return "\n".join(lines)
