"""A flight session on one vehicle: the state machine of `hil fly`.

    connect -> preflight -> arm -> takeoff -> stream (the dialect's pre-stream) -> OFFBOARD -> settle
            -> replay (setpoint k due at t0 + t_k) -> hold the last point -> land -> disarmed

Every setpoint passes `safety.guard.Guard.apply` (the only road to the
vehicle). `safety.monitor.RuntimeMonitor` watches the link from the first
heartbeat, the fence from the takeoff command on (the climb included), and
the mocap/estimate age from OFFBOARD; a takeoff target outside the fence minus
its margin is refused before arming; its trigger is executed here: ``land`` / ``hold`` commanded to the
vehicle, ``abort`` when the vehicle can no longer be commanded. Ctrl-C or
SIGTERM (``Interrupts``) stops streaming and lands; a second one force-
disarms. Any way out of the air ends in `hil.session.landing.Landing`, bounded in time.

Times are vehicle seconds (`hil.session.scheduler.SessionClock`): setpoints are due on
its extrapolation (``now``), ages and bounds (monitor, phases, preflight) on the
vehicle's clock as observed (``observed``: a starved sped-up emulator stands still).

The vehicle is a ``hil.vehicle.interface.Vehicle`` and everything autopilot-specific
(mode encoding, takeoff recipe, pre-stream time, reading its failsafe) is its
``hil.vehicle.dialect.Dialect``: nothing here knows PX4.

(Longer than most modules on purpose: one state machine, every phase and every
way out of it in one place, so a reader can check each exit passes `Landing`.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from hil.vehicle.interface import VehicleStatus

if TYPE_CHECKING:
    from firmware_model.wire.mavlink import MavMessage
    from hil.rundir.directory import RunWriter

import math
import time
from typing import Callable, Mapping, Protocol

from firmware_model.wire.frames import Vec3, yaw_of_quat
from firmware_model.wire.mavlink import LANDED_ON_GROUND, MAV_RESULT_ACCEPTED
from hil.replay.plan import Plan
from hil.session.landing import Interrupts, Landing
from hil.session.outcome import Outcome, Stop, Timeouts
from hil.session.preflight import preflight_problems
from hil.session.scheduler import RunQueueWait, Scheduler, SessionClock
from hil.vehicle.interface import Dialect, FlightMode, Measurement, Vehicle, VehicleMeasurement, measured_at
from safety.geofence import Geofence
from safety.guard import Guard, GuardedSetpoint
from safety.monitor import ABORT, RuntimeMonitor
from safety.profile import LabProfile
from trajectories.errors import FlightAborted, KickflightError, SafetyRefusal


class VehicleLog(Protocol):
    """Where the session writes each vehicle status it receives (``hil.fly.telemetry.TelemetryWriter``)."""

    def vehicle(self, wall: float, status: VehicleStatus) -> None:
        """Record ``status`` received at monotonic ``wall`` s."""


class Session:
    """Flies one plan on one vehicle; `run` returns the Outcome (never raises for in-flight failures)."""

    def __init__(self, client: Vehicle, clock: SessionClock, plan: Plan, profile: LabProfile, *,
                 writer: RunWriter, interrupts: Interrupts, measurement: Measurement | None = None,
                 require_vision: bool = False, telemetry: VehicleLog | None = None,
                 progress: Callable[[int, int, float], None] | None = None,
                 vehicle_alive: Callable[[], str | None] = lambda: None,
                 helpers_alive: Callable[[], str | None] = lambda: None,
                 log: Callable[[str], None] = lambda line: None, timeouts: Timeouts = Timeouts(),
                 gains: Mapping[str, float] | None = None, before_arm: Callable[[], None] = lambda: None,
                 goto_every: int | None = None) -> None:
        self.client = client
        self.goto_every = goto_every  # --stream goto: every Nth frame a goTo N frames ahead (None: setpoints)
        self.clock = clock
        self.plan = plan
        self.profile = profile
        self.guard = Guard(profile)
        self.writer = writer
        self.interrupts = interrupts
        self.measurement = measurement or VehicleMeasurement(client)
        self.mocap = measurement is not None
        self.require_vision = require_vision
        self.telemetry = telemetry
        self.progress = progress
        self.vehicle_alive = vehicle_alive
        self.helpers_alive = helpers_alive  # a helper (the mocap bridge) gone: land, the vehicle is still there
        self.log = log
        self.to = timeouts
        self.gains = dict(gains or {})  # --gains: PARAM_SET before preflight, each read back
        self.before_arm = before_arm  # after preflight (params.json reads the parameters it arms with)
        self.scheduler = Scheduler(clock, should_stop=lambda: self.interrupts.count > 0)
        self.monitor: RuntimeMonitor | None = None
        self.airborne = False  # the fence is watched from the takeoff command on (the estimate from OFFBOARD)
        self.offboard = False  # OFFBOARD confirmed: leaving it is a failsafe
        self.outcome = Outcome()
        self.landing = Landing(client, clock, interrupts, self.outcome, bounds=timeouts.landing,
                               vehicle_alive=self._gone, log=log)
        self._period = 1.0 / plan.fps
        self._offboard_wall = 0.0
        self._started = time.monotonic()
        self._last_guard_t = -math.inf
        self._yaw = 0.0  # rad, z-up heading held throughout (the vehicle's own at takeoff)
        self.dialect: Dialect | None = None  # the vehicle's, known once connected
        client.add_listener(self._on_message)

    # -- receive-thread hook -------------------------------------------------------------------
    def _on_message(self, msg: MavMessage, wall: float) -> None:
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            self.clock.observe(wall, int(tb))
        mon = self.monitor
        if not self.clock.synced:
            return
        now = self.clock.observed_at(wall)
        if mon is not None:
            mon.update_link(now)
        if msg.get_type() == "LOCAL_POSITION_NED":
            status = self.client.status()
            if self.telemetry is not None:
                self.telemetry.vehicle(wall, status)
            if not self.mocap and mon is not None and status.pos_zup is not None:
                mon.update_estimate(now)
                if self.airborne:
                    mon.update_position(now, status.pos_zup)

    def on_mocap(self, wall: float, pos: Vec3) -> None:
        """Feed a mocap sample received at host time ``wall`` to the monitor (the bridge's thread)."""
        mon = self.monitor
        if mon is None or not self.clock.synced:
            return
        now = self.clock.observed_at(wall)
        mon.update_estimate(now)
        if self.airborne:
            mon.update_position(now, pos)

    # -- the state machine ---------------------------------------------------------------------
    def run(self) -> Outcome:
        """Fly the plan; return how it went. FlightAborted only before anything left the ground."""
        out = self.outcome
        try:
            self._connect()
            self._preflight()
            self._arm()
            self._takeoff()
            self._go_offboard()
            self._settle()
            self._replay()
            self._hold_last()
            out.phase = "land"
            self.landing.land()
            out.completed = out.landed or out.disarmed
            if not out.completed:
                out.reason = f"landing not confirmed within {self.to.landing.land_s:g} s"
        except Stop as stop:
            out.reason = stop.reason
            if out.failsafe is None:
                out.failsafe = stop.trigger.as_dict() if stop.trigger is not None else stop.failsafe
            self.offboard = self.airborne = False
            self.landing.bring_down(stop.action, stop.reason)
        except KickflightError as exc:  # a phase failed (no ACK, refused, timed out): land if we flew
            out.reason = str(exc)
            self.offboard = self.airborne = False
            self.landing.bring_down("land" if self._maybe_airborne() else "none", str(exc))
        except Exception as exc:  # a bug of ours must not leave a vehicle flying: land, then report it
            out.reason = f"internal error: {type(exc).__name__}: {exc}"
            self.offboard = self.airborne = False
            self.landing.bring_down("land" if self._maybe_airborne() else "none", out.reason)
            raise
        finally:
            if self.monitor is not None:
                out.triggers = self.monitor.records()
                if out.failsafe is None:
                    out.failsafe = self.monitor.failsafe_record()
            out.jitter = self.scheduler.stats()
        return out

    def _gone(self) -> str | None:
        """Return why the vehicle can no longer be commanded (process gone, link silent), or None."""
        dead = self.vehicle_alive()
        if dead:
            return dead
        if self.monitor is not None:
            self.monitor.poll(self.clock.observed())  # records a link loss even after another trigger latched
            for trig in self.monitor.triggers():
                if trig.kind == "link":
                    return trig.cause
        return None

    def _maybe_airborne(self) -> bool:
        s = self.client.status()
        return s.armed or s.landed_state not in (0, LANDED_ON_GROUND)

    def _phase(self, name: str) -> None:
        self.outcome.phase = name
        vt = f", vehicle time {self.clock.now():.2f} s" if self.clock.synced else ""
        self.log(f"fly: {name} (host +{time.monotonic() - self._started:.2f} s{vt})")

    def _check(self, *, flying: bool = True) -> None:
        """Raise Stop when something requires ending the flight (interrupt, vehicle gone, monitor, mode)."""
        armed_wall = self.outcome.armed_wall  # None: never armed
        if armed_wall is not None and not self.client.status().armed:
            # PX4's auto-disarm (COM_DISARM_PRFLT, COM_DISARM_LAND) or another ground station: say what it said
            texts = self.client.statustexts_since(armed_wall)
            raise Stop("the vehicle disarmed on its own" + (f" (vehicle says: {texts[-1]!r})" if texts else ""),
                       "none")
        if self.interrupts.count:
            raise Stop(f"interrupted by {self.interrupts.signals[0]}", "land" if flying else "none")
        dead = self.vehicle_alive()
        if dead:
            raise Stop(dead, ABORT)
        now = self.clock.observed()
        helper = self.helpers_alive()
        if helper:  # the vehicle still answers: bring it down, never leave it to be stopped in the air
            raise Stop(helper, "land" if flying else "none",
                        failsafe={"t": round(now, 3), "cause": helper, "action": "land", "kind": "helper"})
        if self.monitor is not None:
            trig = self.monitor.poll(now)
            if trig is not None and (flying or trig.action == ABORT):
                raise Stop(f"failsafe ({trig.kind}) at vehicle time {trig.t:.2f} s: {trig.cause} -> {trig.action}",
                            trig.action, trig)
        if self.offboard:
            assert self.dialect is not None  # set on connect, before offboard
            took_over = self.dialect.failsafe(self.client.status(), FlightMode.OFFBOARD)
            if took_over is not None:
                texts = self.client.statustexts_since(self._offboard_wall)
                said = f" (vehicle says: {texts[-1]!r})" if texts else ""
                cause = f"{took_over}{said}"
                raise Stop(cause, "land", failsafe={"t": round(now, 3), "cause": cause, "action": "land",
                                                     "kind": "vehicle"})

    def _wait(self, what: str, timeout_s: float, cond: Callable[[], bool], *, flying: bool = False) -> None:
        """Wait (vehicle s, as observed) until ``cond()``; FlightAborted naming ``what`` on timeout."""
        end = self.clock.observed() + timeout_s
        while not cond():
            self._check(flying=flying)
            if self.clock.observed() > end:
                raise FlightAborted(f"{what}: not within {timeout_s:g} s")
            time.sleep(0.01)

    def _connect(self) -> None:
        self._phase("connect")
        deadline = time.monotonic() + self.to.heartbeat_wall_s
        while self.client.status().heartbeats == 0:
            if self.interrupts.count:
                raise Stop(f"interrupted by {self.interrupts.signals[0]} before the vehicle answered", "none")
            dead = self.vehicle_alive()
            if dead:
                raise Stop(dead, "none")
            if time.monotonic() > deadline:
                raise FlightAborted(f"--vehicle {self.client.url}: no vehicle heartbeat within "
                                    f"{self.to.heartbeat_wall_s:g} s (is it running and sending to this address?)")
            time.sleep(0.02)
        wall_end = time.monotonic() + 5.0
        while not self.clock.synced and time.monotonic() < wall_end:
            time.sleep(0.01)
        if not self.clock.synced:
            raise FlightAborted(f"--vehicle {self.client.url}: no telemetry with time_boot_ms within 5 s of the "
                                "heartbeat")
        s = self.client.status()
        dialect = self.client.dialect
        if dialect is None:
            raise FlightAborted(f"--vehicle {self.client.url}: the vehicle reports MAV_AUTOPILOT {s.autopilot}, "
                                "for which kickflight has no dialect (it speaks PX4)")
        self.dialect = dialect
        self.monitor = RuntimeMonitor(self.profile, t0=self.clock.observed(), watch_estimate=False,
                                      stalled=RunQueueWait())
        self.log(f"fly: vehicle sysid {s.sysid} ({dialect.name}) in {s.mode_name}")

    def _preflight(self) -> None:
        self._phase("preflight")
        for name, value in self.gains.items():  # the PARAM_VALUE echo is the read-back (set_param raises)
            self.client.set_param(name, value)
        if self.gains:
            self.log(f"fly: {len(self.gains)} gains written to the vehicle and read back")
        problems: list[str] = []

        def ready() -> bool:
            problems[:] = preflight_problems(self.client.status(), self.clock.observed(),
                                             require_vision=self.require_vision)
            if not self.clock.rate_known():
                problems.append("the vehicle clock rate is not measured yet")
            return not problems

        since = time.monotonic()
        try:
            self._wait("preflight", self.to.preflight_s, ready)
        except FlightAborted:
            # a vehicle that drops unsigned or wrongly signed messages says so: then that is the cause to name
            signing = [t for t in self.client.statustexts_since(since) if t.startswith("Signing:")]
            why = f"; the vehicle says {signing[-1]!r}: every sender needs --signing-key" if signing else ""
            raise FlightAborted("preflight failed: " + "; ".join(problems) + why) from None
        self.clock.start()
        self.log(f"fly: preflight ok; clock {'follows the vehicle' if self.clock.follow else 'real time'}"
                 f" (vehicle runs at {self.clock.measured_rate():.2f}x)")

    def _refusal(self, what: str, result: int, since: float) -> FlightAborted:
        reason = self.client.reason_since(since)
        said = f" (vehicle says: {reason!r})" if reason else ""
        return FlightAborted(f"{what} refused by the vehicle: {self.client.result_name(result)}{said}")

    def _arm(self) -> None:
        start = self.plan.start
        if not Geofence.inner(self.profile).contains(start):  # the takeoff climbs straight to it: refuse first
            raise SafetyRefusal(f"takeoff target ({start[0]:.3f}, {start[1]:.3f}, {start[2]:.3f}) m is outside the "
                                f"fence minus its margin: refused before arming")
        here = self.client.status().pos_zup
        fence = Geofence.outer(self.profile)
        if here is not None and not fence.contains((here[0], here[1], fence.lo[2])):  # it would climb outside
            raise SafetyRefusal(f"the vehicle stands at x = {here[0]:.3f}, y = {here[1]:.3f} m, outside the fence "
                                f"({fence.lo[0]:g}..{fence.hi[0]:g}, {fence.lo[1]:g}..{fence.hi[1]:g} m): refused "
                                f"before arming")
        self.before_arm()
        self._phase("arm")
        # the climb is set up first, so the takeoff follows the arm in one command
        self.client.prepare_takeoff(self.plan.start[2] - (here[2] if here is not None else 0.0))
        since = time.monotonic()
        result = self.client.arm(True)
        if result != MAV_RESULT_ACCEPTED:
            raise self._refusal("arming", result, since)
        try:
            self._wait("arming confirmed in the heartbeat", self.to.arm_s, lambda: self.client.status().armed)
        except FlightAborted as exc:  # accepted, then undone (a Crazyflie's supervisor answers after the ACK)
            texts = self.client.statustexts_since(since)
            why = [t for t in texts if "denied" in t.lower() or "refused" in t.lower()] or texts
            raise FlightAborted(f"{exc}" + (f" (vehicle says: {why[-1]!r})" if why else "")) from None
        self.outcome.armed_wall = since  # a run that never armed is "not started"

    def _takeoff(self) -> None:
        self._phase("takeoff")
        target_z = self.plan.start[2]
        status = self.client.status()
        if status.quat_zup is not None:  # keep the heading the vehicle stands with: no spin on OFFBOARD
            self._yaw = yaw_of_quat(*status.quat_zup)
        since = time.monotonic()
        # the fence is watched from here (all faces but the floor the vehicle rises through), not from OFFBOARD
        assert self.monitor is not None  # set before take-off
        self.monitor.climbing = True
        self.airborne = True
        result = self.client.takeoff()
        if result != MAV_RESULT_ACCEPTED:
            raise self._refusal("takeoff", result, since)

        def reached() -> bool:
            s = self.client.status()
            return s.pos_zup is not None and abs(s.pos_zup[2] - target_z) <= self.to.takeoff_tol_m

        self._wait(f"takeoff to z = {target_z:.2f} m", self.to.takeoff_s, reached, flying=True)
        self.monitor.climbing = False

    def _stream_point(self, point: Vec3, feedforward: tuple[Vec3, Vec3] | None = None) -> float:
        """Send ``point`` through the guard at the next frame deadline; return the session time sent.

        ``feedforward``: its velocity and acceleration. Else, with a feedforward plan, hover points carry zero
        velocity and acceleration: one type_mask (2048), as MAVSDK's.
        """
        t = max(self.clock.now(), self._last_guard_t + self._period)
        vel: Vec3 | None
        acc: Vec3 | None
        if feedforward is not None:
            vel, acc = feedforward
        else:
            vel = acc = (0.0, 0.0, 0.0) if self.plan.feedforward else None
        sp = self.guard.apply(t, point, vel, acc, self._yaw)
        if self._send_at(sp, t) is None:
            self._check()  # raises: only an interrupt stops a wait
        self._last_guard_t = t
        return t

    def _send_at(self, sp: GuardedSetpoint, t: float, goto_s: float | None = None) -> float | None:
        """Send ``sp`` at session time ``t`` (a goTo over ``goto_s`` s if given), packed where the spin starts;
        return its deadline (None: stopped)."""
        if self.scheduler.wait_until(t, spin=False) is None:
            return None
        return self.client.send_setpoint(sp.pos, sp.vel, sp.acc, sp.yaw, time_boot_ms=int(round(t * 1000.0)),
                                         at=lambda: self.scheduler.wait_until(t), goto_s=goto_s)

    def _go_offboard(self) -> None:
        self._phase("offboard")
        start = self.plan.start
        assert self.dialect is not None  # set on connect
        prestream = self.to.prestream_s if self.to.prestream_s is not None else self.dialect.prestream_s
        t_end = self.clock.now() + prestream
        while self.clock.now() < t_end:
            self._stream_point(start)
            self._check()
        since = time.monotonic()
        pending = self.client.set_mode_start(FlightMode.OFFBOARD)
        while (result := pending.poll()) is None:
            self._stream_point(start)
            self._check()
        if result != MAV_RESULT_ACCEPTED:
            raise self._refusal("OFFBOARD", result, since)
        t_end = self.clock.observed() + self.to.offboard_confirm_s
        while self.client.status().mode is not FlightMode.OFFBOARD:
            if self.clock.observed() > t_end:
                raise FlightAborted(f"OFFBOARD accepted but the heartbeat does not show it within "
                                    f"{self.to.offboard_confirm_s:g} s")
            self._stream_point(start)
            self._check()
        self.offboard = True
        self._offboard_wall = time.monotonic()
        assert self.monitor is not None  # set before take-off
        self.monitor.watch_estimate = True

    def _measured(self, now: float) -> Vec3 | None:
        return measured_at(self.measurement, now)

    def _settle(self) -> None:
        self._phase("settle")
        start = self.plan.start
        t_min = self.clock.now() + self.to.settle_min_s
        t_max = self.clock.now() + self.to.settle_max_s
        while True:
            t = self._stream_point(start)
            self._check()
            m = self._measured(t)
            err = math.dist(m, start) if m is not None else math.inf
            if (t >= t_min and err <= self.to.settle_tol_m) or t >= t_max:
                self.outcome.start_error_m = err if math.isfinite(err) else None
                if err > self.to.settle_tol_m:
                    self.log(f"fly: start point not reached within {self.to.settle_max_s:g} s "
                             f"({err * 1000:.1f} mm off): replaying anyway")
                return

    def _replay(self) -> None:
        self._phase("replay")
        plan = self.plan
        out = self.outcome
        t0 = max(self.clock.now(), self._last_guard_t) + self._period
        vel, acc = (plan.vel, plan.acc) if plan.feedforward else (None, None)
        n_go = self.goto_every
        sp: GuardedSetpoint | None = None
        for k in range(plan.n):
            tk = t0 + float(plan.t[k] - plan.t[0])
            if n_go is None:
                sp = self.guard.apply(tk, plan.pos[k], None if vel is None else vel[k],
                                      None if acc is None else acc[k], self._yaw)
                deadline = self._send_at(sp, tk)
                self._last_guard_t = tk
            elif k % n_go == 0:  # a goTo to the point N frames ahead, due there in N frame periods
                j = min(k + n_go, plan.n - 1)
                tj = t0 + float(plan.t[j] - plan.t[0])
                sp = self.guard.apply(max(tj, self._last_guard_t + 1e-6), plan.pos[j], None, None, self._yaw)
                deadline = self._send_at(sp, tk, goto_s=n_go * self._period)
                self._last_guard_t = sp.t
            else:  # between goTos: nothing to send, the frame is still recorded at its time
                deadline = self.scheduler.wait_until(tk)
            if deadline is None:
                self._check()  # raises: only an interrupt stops a wait
            assert deadline is not None and sp is not None
            now = self.clock.now()
            if n_go is None or k % n_go == 0:
                self.scheduler.sent(deadline)
                out.sent += 1
                out.send_times.append(now)
                out.replay_boot_ms.append(int(round(tk * 1000.0)))
            out.asked.append(sp.pos)
            m = self._measured(now)
            if m is not None:
                ref = plan.ref[k]
                self.writer.add(float(plan.t[k] - plan.t[0]), (float(ref[0]), float(ref[1]), float(ref[2])), m)
                if self.progress is not None:
                    self.progress(k + 1, plan.n, math.dist(m, sp.pos))
            self._check()

    def _hold_last(self) -> None:
        self._phase("hold")
        last = self.plan.last
        t_end = self.clock.now() + self.to.hold_s
        while self.clock.now() < t_end:
            self._stream_point(last)
            self._check()
        self.offboard = self.airborne = False
