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
import signal
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_model.wire.ports import MAX_INSTANCE, ports
from firmware_model.wire.vehicle_url import VehicleKind, VehicleTarget, parse_vehicle
from trajectories.errors import FlightAborted, InputError, SafetyRefusal

READY_PREFIX = "emulate: ready"
NOT_STARTED = "not started"  # metrics.json fly.result of a run that never armed: nothing to score
EMULATOR_READY_TIMEOUT_S = 120.0  # s: a cold numba cache compiles the flight stack first
BRIDGE_READY_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class FlyOptions:
    """The `hil fly` command line, validated."""

    traj: str
    vehicle: str  # what --vehicle says: "emulated", a pymavlink URL, crazyflie:... (``wire.vehicle_url``)
    controller: str = "pid"
    profile: str | None = None
    feedforward: bool = False
    speed: float = 1.0
    instance: int = 0
    mocap: str = "internal"  # "internal" | "zenoh"
    out: str | None = None
    signing_key: str | None = None
    view_port: int | None = None  # --view: serve the live view on 127.0.0.1:view_port (0: any free port)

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
        return t.url if t.kind is VehicleKind.MAVLINK else ports(self.instance).host_url


def validate(opts: FlyOptions) -> None:
    """Raise InputError naming the option for anything malformed."""
    if not (math.isfinite(opts.speed) and 0.0 < opts.speed <= 50.0):
        raise InputError(f"--speed {opts.speed:g}: must be > 0 and <= 50")
    if not 0 <= opts.instance <= MAX_INSTANCE:
        raise InputError(f"--instance {opts.instance}: must be within 0..{MAX_INSTANCE} (UDP ports 14540+N)")
    if opts.mocap not in ("internal", "zenoh"):
        raise InputError(f"--mocap {opts.mocap!r}: must be internal or zenoh")
    target = opts.target
    if target.kind in (VehicleKind.CRAZYFLIE, VehicleKind.CRAZYFLIE_EMULATED):
        raise InputError(f"--vehicle {opts.vehicle}: the Crazyflie gateway is not part of this build yet")
    if opts.view_port is not None and not 0 <= opts.view_port <= 65535:
        raise InputError(f"--view-port {opts.view_port}: must be within 0..65535 (0: any free port)")
    if not opts.emulated and opts.speed != 1.0:
        raise InputError("--speed: only for --vehicle emulated (a real vehicle flies in real time)")


def safety_check(traj: Any, profile: Any, params: Any) -> Any:
    """Return the envelope CheckReport of ``traj``; SafetyRefusal (exit 3) naming the violation."""
    from safety.envelope import VehicleEnvelope, check

    envelope = VehicleEnvelope(mass=params.mass, max_thrust=params.max_thrust, max_tilt_deg=params.max_tilt_deg,
                               g=params.g, name="Crazyflie 2.x")
    report = check(traj, profile, envelope)
    if report.violations:
        raise SafetyRefusal(report.refusal_summary() + " (nothing was started or armed)")
    return report


def default_out(trajectory_id: str, controller: str, feedforward: bool) -> str:
    """Return the default run directory under runs/."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    return f"runs/{trajectory_id}-{controller}{'-ff' if feedforward else ''}-fly-{stamp}"


def emulator_argv(opts: FlyOptions, zenoh_config: str | None) -> list[str]:
    """Return the command line of the emulator child."""
    from hil.child_process import hil_argv

    argv = hil_argv("emulate", "--instance", str(opts.instance), "--controller", opts.controller,
                    "--speed", f"{opts.speed:g}", "--mocap", opts.mocap)
    if opts.profile:
        argv += ["--profile", opts.profile]
    if opts.signing_key:
        argv += ["--signing-key", opts.signing_key]
    if zenoh_config:
        argv += ["--zenoh-config", zenoh_config]
    return argv


@dataclass
class FlyResult:
    """What a finished (or aborted) fly run produced."""

    directory: Path
    metrics: Any  # hil.rundir.Metrics
    outcome: Any  # hil.session.Outcome
    summary: str


class _Signals:
    """SIGINT/SIGTERM -> Interrupts.request for the duration of a flight, then the old handlers back."""

    def __init__(self, interrupts: Any) -> None:
        self.interrupts = interrupts
        self.old: dict[int, Any] = {}

    def __enter__(self) -> "_Signals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread (tests calling fly() from a thread)
                pass
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        self.interrupts.request(signal.Signals(signum).name)

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.old.items():
            signal.signal(sig, handler)


def fly(opts: FlyOptions, log=print) -> FlyResult:
    """Run one fly session end to end; return its result (FlightAborted only before the run directory exists)."""
    from hil.child_process import BRIDGE_READY_PREFIX, Child, bridge_argv
    from hil.fly_outputs import FlyOutputs, ParamsBeforeArm, zenoh_endpoints
    from hil.mavlink_client import MavlinkClient
    from hil.plan import build_plan
    from hil.progress import Progress
    from hil.rundir import RunWriter
    from hil.scheduler import SessionClock
    from hil.landing import Interrupts
    from hil.session import Session
    from hil.simulate import check_controller, vehicle_params
    from hil.telemetry import TelemetryWriter
    from safety.profile import load_profile
    from trajectories import load_trajectory

    validate(opts)
    traj = load_trajectory(opts.traj)
    check_controller(opts.controller)
    profile = load_profile(opts.profile)
    params = vehicle_params(profile)
    key = None
    if opts.signing_key:
        from firmware_model.px4.signing import load_signing_key

        key = load_signing_key(opts.signing_key)
    safety_check(traj, profile, params)
    plan = build_plan(traj, profile, opts.feedforward)

    out = Path(opts.out or default_out(traj.id, opts.controller, opts.feedforward))
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot create the run directory: {exc.strerror}") from None
    vehicle_label = "emulated" if opts.emulated else opts.vehicle
    mode = "feedforward" if opts.feedforward else "position"
    progress = Progress(plan.duration)
    client = outputs = None
    try:
        client = MavlinkClient(opts.url, tlog_path=out / "session.tlog", signing_key=key)
        outputs = FlyOutputs.open(out, client, labels={"trajectory": traj.id, "controller": opts.controller,
                                                       "mode": mode, "vehicle": vehicle_label},
                                  profile=profile, plan=plan, view_port=opts.view_port, say=progress.line)
    except (InputError, FlightAborted):  # a bad option, or a tcp: vehicle that is not there: nothing flew
        if client is not None:
            client.close()
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise
    writer = outputs.tap.wrap_writer(RunWriter(out, trajectory=traj, controller=opts.controller, mode=mode,
                                               vehicle=vehicle_label))
    say = outputs.log
    readback = ParamsBeforeArm(client, opts.controller, opts.instance if opts.emulated else None, out)
    interrupts = Interrupts()
    scratch = tempfile.TemporaryDirectory(prefix="kickflight-fly-")  # zenoh configs of the children
    children: list[Child] = []
    telemetry = mocap_feed = None
    outcome = None
    session = None
    with _Signals(interrupts):
        try:
            telemetry = TelemetryWriter(out / "telemetry.csv", time.monotonic())
            configs: dict[str, str] = {}
            if opts.mocap == "zenoh":
                from hil.mocap_feed import MocapFeed, write_configs

                if opts.emulated:
                    configs = write_configs(Path(scratch.name), opts.instance)
                mocap_feed = MocapFeed(configs.get("host"), opts.instance, outputs.tap.tee(telemetry))
                outputs.publish_setpoints(mocap_feed.session, f"cf{1 + opts.instance}", zenoh_endpoints(configs))
            if opts.emulated:
                emu = Child("the emulated vehicle", emulator_argv(opts, configs.get("emulator")),
                            out / "emulator.log", READY_PREFIX)
                children.append(emu)
                say(f"fly: started the emulated vehicle (instance {opts.instance}, pid {emu.pid})")
                emu.wait_ready(EMULATOR_READY_TIMEOUT_S, lambda: interrupts.count > 0)
                if opts.mocap == "zenoh":
                    argv = bridge_argv(instance=opts.instance, zenoh_config=configs["bridge"], speed=opts.speed,
                                       lost_after_s=profile.failsafe.mocap_timeout_s)
                    br = Child("the mocap bridge", argv, out / "bridge.log", BRIDGE_READY_PREFIX)
                    children.append(br)
                    say(f"fly: started the mocap bridge (pid {br.pid})")
                    br.wait_ready(BRIDGE_READY_TIMEOUT_S, lambda: interrupts.count > 0)

            def vehicle_alive() -> str | None:
                for ch in children:
                    code = ch.exited()
                    if code is not None:
                        how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
                        return f"{ch.name} {how} mid-flight (last output: {ch.last_error()})"
                return None

            clock = SessionClock(opts.speed)
            session = Session(client, clock, plan, profile, writer=writer, interrupts=interrupts,
                              measurement=mocap_feed, require_vision=opts.mocap == "zenoh", telemetry=telemetry,
                              progress=progress.update, vehicle_alive=vehicle_alive, log=say,
                              before_arm=readback.read)
            outputs.clock = clock
            if mocap_feed is not None:
                mocap_feed.clock = clock
                mocap_feed.listener = session.on_mocap
            outcome = session.run()
        except FlightAborted as exc:
            # before the session could start (a child that never became ready, an interrupt while waiting)
            from hil.session import Outcome

            outcome = Outcome(reason=str(exc))
        except InputError:
            # a bad option only the children or zenoh could see (a busy port): no run directory is left
            writer.close()
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise
        finally:
            client.close()
            outputs.end(_end_line(outcome))
            outputs.close()
            if mocap_feed is not None:
                mocap_feed.close()
            if telemetry is not None:
                telemetry.close()
            for ch in reversed(children):
                ch.stop()
            scratch.cleanup()
    readback.write()
    from hil.rundir import fence_record

    extra = {**_extra_metrics(opts, session, outcome, client), "fence": fence_record(profile)}
    if outputs.tap.errors:  # session.mcap, the view or the setpoint key failed mid-flight (the flight went on)
        extra["observer_errors"] = dict(outputs.tap.errors)
    metrics = writer.finish(extra)
    summary = summary_table(metrics, outcome, out)
    outputs.stop_view(out)
    return FlyResult(directory=out, metrics=metrics, outcome=outcome, summary=summary)


def _end_line(outcome: Any) -> str:
    if outcome is None:
        return "fly: ended before the session started"
    return "fly: completed" if outcome.completed else f"fly: ABORTED: {outcome.reason}"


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


def summary_table(metrics: Any, outcome: Any, out: Path) -> str:
    """Return the end-of-flight table (scores, timing, safety, where the report is)."""
    m = metrics

    def f(v: Any, scale: float = 1.0, fmt: str = ".3f") -> str:
        return "n/a" if v is None else format(v * scale, fmt)

    j = m.send_jitter_ms or {}
    s = m.safety
    fs = s.get("failsafe")
    if (m.extra.get("fly") or {}).get("result") == NOT_STARTED:
        return (f"{m.trajectory} {m.controller} ({m.mode}, {m.vehicle}): NOT STARTED: {outcome.reason}\n"
                f"run directory: {out} (logs only, nothing was flown)")
    lines = [
        f"{m.trajectory} {m.controller} ({m.mode}, {m.vehicle}): "
        f"{'completed' if outcome.completed else 'ABORTED: ' + str(outcome.reason)}",
        f"{'axis':<5} {'MSE [1e-3 m^2]':>15} {'DTW [m]':>9} {'lag [s]':>8}",
    ]
    for a in ("x", "z"):
        lines.append(f"{a:<5} {f(m.mse[a], 1e3):>15} {f(m.dtw[a]):>9} {f(m.lag_s[a]):>8}")
    lines += [
        f"setpoints {m.samples} over {m.duration_s:.2f} s at {f(m.setpoint_rate_hz, fmt='.2f')} Hz; "
        f"send jitter p50 {f(j.get('p50'))} ms, p99 {f(j.get('p99'))} ms, max {f(j.get('max'))} ms",
        f"guard: {s.get('clamped', 0)} clamped, {s.get('breaches', 0)} breaches; failsafe: "
        f"{'none' if not fs else str(fs.get('cause')) + ' -> ' + str(fs.get('action'))}",
        f"run directory: {out} (report: {out / 'report.md'})",
    ]
    return "\n".join(lines)
