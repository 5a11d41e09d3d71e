"""The emulated PX4 vehicle: a ``VehicleCore`` run against the wall clock behind two MAVLink 2 UDP links.

``Vehicle(config).run(stop)`` is ``hil emulate``. One thread, one loop:

1. wake at the next deadline of an absolute schedule (``w0 + ticks / (1000
   speed)``, so sleeping never accumulates drift), at most every 1 ms of
   wall time;
2. read a bounded number of datagrams from each link (a flood costs a
   bounded time per cycle; the kernel drops the rest) and handle them
   (``firmware_model.px4.handlers``);
3. step the physics to where the schedule says it should be, in chunks that
   end on the next event: the commander tick (200 Hz vehicle time), a virtual
   mocap frame, a truth-log row;
4. at each commander tick: the core (``firmware_model.px4.core``) lets the
   PX4 commander decide the target and hands it to the flight stack, due
   telemetry goes out.

Every lateness (wake time minus deadline) is recorded; ``timing()`` summarises
them, and the stop line reports them. The ground truth log (``--truth-log``)
is written incrementally (header first, rows flushed at least once a second),
so it is valid CSV up to the last second after a kill.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, TextIO

from pymavlink.dialects.v20 import common as mavlink2

from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2
from firmware_model.loop import Events, WallSchedule
from firmware_model.options import Controller, MocapMode
from firmware_model.px4 import telemetry
from firmware_model.px4.core import CoreConfig, VehicleCore
from firmware_model.px4.geo import PX4_SITL_HOME, GeoOrigin
from firmware_model.px4.geofence import FenceBox
from firmware_model.px4.handlers import MessageHandler
from firmware_model.px4.link import LinkCounters, LinkFaults, MavlinkLink, Received
from firmware_model.px4.lockstep import SetpointLockstep
from firmware_model.px4.signing import SigningStreams
from firmware_model.px4.stack import TICK_HZ, FlightStack
from firmware_model.wire.ports import MAX_INSTANCE, ports
from firmware_model.wire.ready import EMULATE_READY

if TYPE_CHECKING:
    from firmware_model.crazyflie.virtual_mocap import VirtualMocap
from trajectories.errors import InputError, parse_choice

COMMANDER_TICKS = 5  # commander + telemetry every 5 ms of vehicle time (200 Hz; PX4's commander runs ~100 Hz)
KEEPALIVE_S = 0.02  # s of wall time between the telemetry a vehicle held in lockstep repeats
KEEPALIVE = (mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
INPUT_BUDGET_S = 0.0005  # s of wall time per cycle for reading + handling input
MAX_DATAGRAMS = 16  # per link per cycle


@dataclass(frozen=True)
class VehicleConfig:
    """Everything `hil emulate` configures."""

    instance: int = 0  # PX4 SITL instance number: ports and sysid 1 + instance
    speed: float = 1.0  # vehicle seconds per wall second
    controller: Controller = Controller.PID
    params: CrazyflieParams = field(default_factory=crazyflie2)
    estimate: EstimateModel = field(default_factory=EstimateModel)  # the profile's [estimate]: mocap and link delays
    mocap: MocapMode = MocapMode.INTERNAL  # internal: the Simulator's estimate model; zenoh: ODOMETRY over MAVLink only
    zenoh_config: str | None = None
    faults: LinkFaults = LinkFaults()
    estimate_dropout: tuple[float, float] | None = None  # (start, duration) s of vehicle time
    truth_log: str | None = None  # CSV path
    truth_rate_hz: float = 1000.0
    signing_key: bytes | None = None
    start_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, lab frame: where the vehicle boots on the floor
    duration_s: float | None = None  # stop after this much vehicle time (benchmarks); None = until stopped
    seed: int = 0
    geo: GeoOrigin = PX4_SITL_HOME  # the lab's geo-origin (profile [geo] origin)
    fence: FenceBox | None = None  # the lab fence of `--profile` (firmware_model.px4.geofence)
    lockstep: bool = False  # vehicle time waits for a host stream that fell behind (firmware_model.px4.lockstep)

    def __post_init__(self) -> None:
        if not (0 <= self.instance <= MAX_INSTANCE):
            raise InputError(f"--instance: must be in 0..{MAX_INSTANCE}, got {self.instance}")
        if not (math.isfinite(self.speed) and 0.01 <= self.speed <= 1000.0):
            raise InputError(f"--speed: must be in [0.01, 1000], got {self.speed:g}")
        object.__setattr__(self, "controller", parse_choice(Controller, self.controller, "--controller", "controller"))
        object.__setattr__(self, "mocap", parse_choice(MocapMode, self.mocap, "--mocap", "mocap mode"))
        if not (math.isfinite(self.truth_rate_hz) and 0.0 < self.truth_rate_hz <= TICK_HZ):
            raise InputError(f"--truth-rate: must be in (0, {TICK_HZ}], got {self.truth_rate_hz:g}")
        if self.estimate_dropout is not None:
            a, d = self.estimate_dropout
            if not (math.isfinite(a) and math.isfinite(d) and a >= 0.0 and d > 0.0):
                raise InputError(f"--estimate-dropout: START >= 0 and DURATION > 0 needed, got {a:g}:{d:g}")

    @property
    def sysid(self) -> int:
        """Return the MAVLink system id (1 + instance, as PX4 SITL)."""
        return 1 + self.instance


@dataclass(frozen=True)
class LoopTiming:
    """How well the loop held its schedule (wall time)."""

    cycles: int
    late_p50_ms: float  # wake lateness against the absolute deadline
    late_p99_ms: float
    late_max_ms: float
    behind_max_ms: float  # how far vehicle time trailed the schedule at the end of a cycle (x speed)
    slips: int  # times the schedule was given up (behind > firmware_model.loop.MAX_CATCH_UP_S)
    vehicle_s: float
    wall_s: float
    busy: float  # fraction of wall time not spent waiting


class Vehicle:
    """An emulated PX4 multicopter on MAVLink; binds its ports on construction (InputError if taken)."""

    def __init__(self, config: VehicleConfig, stack: FlightStack | None = None,
                 sockets: tuple[Any, Any] | None = None, hold: Callable[[], bool] | None = None) -> None:
        """``sockets``: the API and GCS links' datagram endpoints instead of UDP ports (in-process tests);
        ``hold``: vehicle time stands still while it is true (lockstep, ``firmware_model.loop.WallSchedule``)."""
        self.config = config
        self.lockstep: SetpointLockstep | None = None
        c = config
        # stack None: the emulated Crazyflie; else a real flight stack (the gateway's), which no virtual mocap sees
        self.core = VehicleCore(CoreConfig(
            sysid=c.sysid, controller=c.controller, params=c.params, estimate=c.estimate,
            external_estimate=c.mocap is MocapMode.ZENOH,
            estimate_dropout=c.estimate_dropout, start_pos=c.start_pos, seed=c.seed, fence=c.fence, geo=c.geo), stack)
        if c.lockstep and hold is None:
            hold = self.lockstep = SetpointLockstep(self.core.commander, self, lambda: self.handler.vision_t)
        self.hold = hold
        self.links: list[MavlinkLink] = []
        self.counters: dict[str, LinkCounters] = {}  # link name -> its counters, filled by close()
        pt = ports(c.instance)
        streams = SigningStreams()  # one replay record for the vehicle: a frame replayed to the other port is stale
        try:
            self.links.append(MavlinkLink("api", pt.api_local, ("127.0.0.1", pt.api_target),
                                          c.sysid, 1, c.faults, c.signing_key, link_id=0, seed=c.seed,
                                          signing_streams=streams, sock=sockets[0] if sockets else None))
            self.links.append(MavlinkLink("gcs", pt.gcs_local, ("127.0.0.1", pt.gcs_target),
                                          c.sysid, 1, c.faults, c.signing_key, link_id=1, seed=c.seed + 1,
                                          signing_streams=streams, sock=sockets[1] if sockets else None))
        except InputError:
            self.close()
            raise
        self.schedules = [telemetry.StreamSchedule(telemetry.API_INTERVALS),
                          telemetry.StreamSchedule(telemetry.GCS_INTERVALS)]
        self.handler = MessageHandler(self.core, self)
        self._pending: list[deque[Received]] = [deque() for _ in self.links]  # per link: read, not yet handled
        self._mocap: VirtualMocap | None = None
        if c.mocap is MocapMode.ZENOH and stack is None:
            from firmware_model.crazyflie.virtual_mocap import (
                VirtualMocap,  # zenoh loads a native library: only when asked
            )

            dropouts = [(c.estimate_dropout[0], sum(c.estimate_dropout))] if c.estimate_dropout else []
            self._mocap = VirtualMocap(f"cf{c.sysid}", c.zenoh_config, dropouts=dropouts, seed=c.seed,
                                       instance=c.instance)
        self._truth: TextIO | None = None
        if c.truth_log:
            self._open_truth(c.truth_log)
        self._behind_max = 0.0
        self._kept = 0.0  # wall time of the last lockstep keepalive
        self._cycles = 0
        self._busy = 0.0
        self._wall_s = 0.0
        self._load = 0.0

    @property
    def t(self) -> float:
        """Return vehicle time (s since boot)."""
        return self.core.t

    # --- truth log --------------------------------------------------------------------------
    def _open_truth(self, path: str) -> None:
        try:
            self._truth = truth = open(path, "w", buffering=1 << 16)
        except OSError as exc:
            raise InputError(f"--truth-log: {path}: {exc.strerror or exc}") from None
        truth.write("# kickflight-truth v1\n# frame: lab z-up (m, m/s, quaternion w,x,y,z body->lab)\n")
        truth.write("t,x,y,z,vx,vy,vz,qw,qx,qy,qz,armed,mode\n")
        truth.flush()
        self._truth_flushed = time.monotonic()

    def _log_truth(self) -> None:
        st = self.core.stack.truth()
        p, v, q = st.pos, st.vel, st.quat
        cmd = self.core.commander
        assert self._truth is not None  # called only with --truth-log
        self._truth.write(f"{self.t:.4f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f},{v[0]:.4f},{v[1]:.4f},{v[2]:.4f},"
                          f"{q[0]:.5f},{q[1]:.5f},{q[2]:.5f},{q[3]:.5f},{int(cmd.armed)},{cmd.mode.name}\n")

    # --- the commander tick -----------------------------------------------------------------
    def _commander_tick(self) -> None:
        core = self.core
        core.tick()
        t = core.t
        self.handler.tick(t)
        snap = None
        for link, sched in zip(self.links, self.schedules, strict=False):  # close() empties links
            due = sched.due(t)
            if due:
                if snap is None:
                    snap = core.snapshot(self._load)
                for msgid in due:
                    telemetry.send(link.mav, msgid, snap)

    # --- the loop ---------------------------------------------------------------------------
    def announce(self, ready: str = EMULATE_READY) -> str:
        """Send the first heartbeats (the vehicle speaks first) and return the ready line, starting ``ready``."""
        self._commander_tick()
        for link in self.links:
            link.flush()
        c = self.config
        pt = ports(c.instance)
        return (f"{ready} instance {c.instance} sysid {c.sysid} api udp:127.0.0.1:{pt.api_target} "
                f"gcs udp:127.0.0.1:{pt.gcs_target}")

    def run(self, stop: Callable[[], bool]) -> LoopTiming:
        """Run until ``stop()`` is true (checked every cycle) or ``duration_s`` of vehicle time; return the timing."""
        c = self.config
        ticks = int(round(self.t * TICK_HZ))
        t_start = ticks
        end_ticks = None if c.duration_s is None else ticks + int(round(c.duration_s * TICK_HZ))
        fds = [link.fileno() for link in self.links]
        sched = self._schedule = WallSchedule(c.speed, ticks, TICK_HZ, self.hold)
        self._events = Events(ticks, COMMANDER_TICKS, self._mocap.model.rate_hz if self._mocap else None,
                               c.truth_rate_hz if self._truth is not None else None)
        busy = 0.0
        while not stop():
            now = time.monotonic()
            if self._cycles:
                sched.woke(now)
            self._cycles += 1
            for link in self.links:
                link.set_clock(self.t, now)
            self._read_input(now)
            target = sched.target(now, ticks, end_ticks)
            if sched.held and now - self._kept >= KEEPALIVE_S:
                self._keepalive(now)
            ticks = self._step_to(ticks, target, now)
            done = time.monotonic()
            if end_ticks is None or target < end_ticks:
                self._behind_max = max(self._behind_max, sched.behind_s(done, ticks) * 1000.0)
            if self._truth is not None and done - self._truth_flushed > 1.0:
                self._truth.flush()
                self._truth_flushed = done
            if end_ticks is not None and ticks >= end_ticks:
                break
            busy += done - now
            sched.wait(now, ticks, fds, self._read_now)
            self._load = busy / max(1e-9, time.monotonic() - sched.started) if self._cycles % 100 == 0 else self._load
        self._busy = busy
        self._wall_s += time.monotonic() - sched.started
        self._vehicle_s = (ticks - t_start) / TICK_HZ
        return self.timing()

    def _step_to(self, ticks: int, target: int, now: float) -> int:
        """Step the physics from ``ticks`` to ``target`` in chunks ending on each event; return the tick reached."""
        stack, ev = self.core.stack, self._events
        while ticks < target:
            nxt = ev.next_stop(ticks, target)
            if nxt > ticks:
                stack.advance_to(nxt / TICK_HZ)
                ticks = nxt
            if self._mocap is not None and ev.mocap_due(ticks):
                st = stack.truth()
                # + 1 ns: the frame falls due on this tick even when float rounding puts it a hair later
                self._mocap.maybe_publish(self.t + 1e-9, st.pos, st.quat)
            if ev.truth_due(ticks):
                self._log_truth()
            if ticks % COMMANDER_TICKS == 0:
                for link in self.links:
                    link.set_clock(self.t, now)
                self._commander_tick()
                for link in self.links:
                    link.flush()
        return ticks

    def _keepalive(self, now: float) -> None:
        """Held in lockstep: say where the vehicle stands, at its standing time, so the host hears a vehicle that
        waits (its observed clock stands still) rather than a silent one."""
        self._kept = now
        snap = self.core.snapshot(self._load)
        for link in self.links:
            link.set_clock(self.t, now)
            for msgid in KEEPALIVE:
                telemetry.send(link.mav, msgid, snap)
            link.flush()

    def _read_now(self) -> None:
        # input arriving mid-wait is read at once (low command latency) without moving the schedule
        now = time.monotonic()
        for link in self.links:
            link.set_clock(self.t, now)
        self._read_input(now)

    def _read_input(self, now: float) -> None:
        """Handle input within INPUT_BUDGET_S; what does not fit waits for the next cycle, never dropped.

        A link reads more datagrams only while fewer than MAX_DATAGRAMS messages wait, so under a
        flood the excess stays in the kernel's socket buffer (which drops it), never in ours; every
        cycle handles at least one waiting message per link, so the backlog always moves. Streamed
        state that a newer message of the same kind from the same sender supersedes (mocap
        estimates, setpoints, heartbeats) is not kept waiting: a late estimate is worse than none.
        """
        budget_end = now + INPUT_BUDGET_S
        for link, pending in zip(self.links, self._pending, strict=False):  # close() empties links
            if len(pending) < MAX_DATAGRAMS:
                refused = link.counters.bad_signatures
                pending.extend(link.receive(MAX_DATAGRAMS))
                if len(pending) > 1:
                    _coalesce(pending)
                if link.counters.bad_signatures > refused and link.refused_from is not None:
                    # the sender cannot tell why it is ignored: name signing (at most once per WARN_EVERY_S)
                    host, port = link.refused_from
                    self.handler.warn(f"Signing: dropped frames from {host}:{port}")  # <= 50 chars: one STATUSTEXT
            handled = 0
            while pending and (handled == 0 or time.monotonic() <= budget_end):
                msg, addr = pending.popleft()
                link.reply_to = addr  # answers go to the asker only
                self.handler.handle(link, msg)
                link.reply_to = None
                handled += 1
        for link in self.links:
            link.flush()

    def timing(self) -> LoopTiming:
        """Return the loop's timing so far."""
        sched = getattr(self, "_schedule", None)
        ms = sched.lateness_ms() if sched is not None else (0.0, 0.0, 0.0)
        wall = self._wall_s
        return LoopTiming(self._cycles, ms[0], ms[1], ms[2], self._behind_max, sched.slips if sched else 0,
                          getattr(self, "_vehicle_s", 0.0), wall, self._busy / wall if wall > 0 else 0.0)

    def close(self) -> None:
        """Close the links, the mocap publisher and the truth log (idempotent); ``counters`` stay readable."""
        self.counters.update({link.name: link.counters for link in self.links})
        for link in self.links:
            link.close()
        self.links = []
        mocap, truth = getattr(self, "_mocap", None), getattr(self, "_truth", None)
        if mocap is not None:
            mocap.close()
            self._mocap = None
        if truth is not None:
            truth.close()
            self._truth = None


# streamed messages a newer one of the same kind from the same sender makes worthless (never commands)
_SUPERSEDED = frozenset(("ODOMETRY", "VISION_POSITION_ESTIMATE", "SET_POSITION_TARGET_LOCAL_NED", "HEARTBEAT",
                         "MANUAL_CONTROL"))


def _coalesce(pending: deque) -> None:
    """Drop waiting streamed messages that a newer one of their kind and sender supersedes (in place).

    Only within a run of streamed messages: a command between two setpoints is handled after the first, as
    it was sent (MAVSDK's ``set_position_ned`` then ``offboard.start()``: dropping the first setpoint for the
    one behind the command would have OFFBOARD refused for want of a stream).
    """
    seen: set = set()
    kept = []
    for msg, addr in reversed(pending):
        kind = msg.get_type()
        if kind in _SUPERSEDED:
            key = (kind, addr, msg.get_srcSystem(), msg.get_srcComponent())
            if key in seen:
                continue
            seen.add(key)
        else:
            seen.clear()  # what came before this message is what it was sent after: keep it
        kept.append((msg, addr))
    if len(kept) != len(pending):
        pending.clear()
        pending.extend(reversed(kept))
