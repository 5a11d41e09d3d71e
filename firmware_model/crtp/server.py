"""`hil emulate --face crtp`: a ``CrtpVehicle`` against the wall clock on UDP 127.0.0.1:19850+N.

One CRTP packet per datagram, as cflib's udp:// driver (cflib/crtp/udpdriver.py) and CrazySim
speak: the driver connects a socket to the port and talks first. One link at a time, as a radio
address: the first sender is the link, answered and sent the log and console packets; every other
sender is ignored (counted in ``refused``) until the link goes quiet for LINK_QUIET_S or its port
is gone (a null packet sent to it comes back as ICMP port unreachable: cflib closed it and a new
client, or a restarted gateway, takes over at once). A null packet (0xFF, the driver's scan
probe) from the link is answered with a null packet. The loop's schedule is the MAVLink vehicle's
(``firmware_model.loop``: wake at the next deadline or on input, slip when 0.25 s behind): read a
bounded number of datagrams, step the physics to where the schedule says in chunks ending on each
commander tick (5 ms vehicle time) and virtual-mocap frame.
"""

from __future__ import annotations

import errno
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from firmware_model.crazyflie.controllers import CONTROLLERS, get_controller
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2
from firmware_model.crazyflie.simulator import Simulator
from firmware_model.crtp.packet import Packet, decode, null_packet
from firmware_model.crtp.vehicle import TICK_S, CrtpVehicle
from firmware_model.loop import Events, WallSchedule
from firmware_model.px4.geofence import FenceBox
from firmware_model.wire.ready import EMULATE_READY
from trajectories.errors import InputError

BASE_PORT = 19850  # cflib udpdriver _BASE_PORT
TICK_HZ = 1000
COMMANDER_TICKS = int(round(TICK_S * TICK_HZ))
MAX_DATAGRAMS = 64  # per cycle
IP_RECVERR = getattr(socket, "IP_RECVERR", 11)  # <linux/in.h>; Python's socket module lacks it
LINK_QUIET_S = 1.0  # s wall: RADIO_ACTIVITY_TIMEOUT_MS; a link silent this long is free for the next client


@dataclass(frozen=True)
class CrtpConfig:
    """Everything `hil emulate --face crtp` configures."""

    instance: int = 0
    speed: float = 1.0
    controller: str = "pid"
    params: CrazyflieParams = field(default_factory=crazyflie2)
    mocap: str = "internal"  # internal: the estimate model; zenoh: publish the true pose, fly on external poses
    zenoh_config: str | None = None
    start_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration_s: float | None = None
    seed: int = 0
    fence: FenceBox | None = None  # the lab's fence (the profile's [fence]), the vehicle's own geofence
    decks: tuple[str, ...] = ()  # the profile's [vehicle] decks (firmware_model.crtp.decks)

    def __post_init__(self) -> None:
        if not (0 <= self.instance <= 200):
            raise InputError(f"--instance: must be in 0..200, got {self.instance}")
        if not (math.isfinite(self.speed) and 0.01 <= self.speed <= 1000.0):
            raise InputError(f"--speed: must be in [0.01, 1000], got {self.speed:g}")
        if self.mocap not in ("internal", "zenoh"):
            raise InputError(f"--mocap: must be internal or zenoh, got {self.mocap!r}")
        get_controller(self.controller)

    @property
    def port(self) -> int:
        return BASE_PORT + self.instance


@dataclass(frozen=True)
class ServerTiming:
    """How well the loop held its schedule (wall time) and what went over the wire."""

    late_p50_ms: float
    late_p99_ms: float
    slips: int
    vehicle_s: float
    wall_s: float
    packets_in: int
    packets_out: int


class CrtpServer:
    """Binds 127.0.0.1:19850+N on construction (InputError if taken) and runs the vehicle until stopped."""

    def __init__(self, config: CrtpConfig) -> None:
        self.config = c = config
        self.vehicle = CrtpVehicle(c.params, c.controller, c.mocap, c.start_pos, c.seed, fence=c.fence, decks=c.decks)
        for name in CONTROLLERS:  # compile (or load) every kernel now: stabilizer.controller switches in flight
            Simulator(c.params, name).step(1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", c.port))
        except OSError as exc:
            self.sock.close()
            raise InputError(f"--instance {c.instance}: UDP 127.0.0.1:{c.port} is taken ({exc.strerror})") from None
        self.sock.setblocking(False)
        # Linux reports a peer's ICMP port unreachable on an unconnected UDP socket only with IP_RECVERR: without
        # it the link's closed port (cflib closed it) was never seen, and a client reconnecting within
        # LINK_QUIET_S lost the packets it sent then (cflib sends its TOC requests once: the connect hung).
        self.sock.setsockopt(socket.IPPROTO_IP, IP_RECVERR, 1)
        self.client: tuple[str, int] | None = None  # the link: the one address answered and sent the log
        self._client_heard = 0.0  # monotonic s of its last datagram
        self.refused = 0  # datagrams from other senders while the link was held
        self.packets_in = self.packets_out = 0
        self._mocap = None
        if c.mocap == "zenoh":
            from firmware_model.crazyflie.virtual_mocap import (
                VirtualMocap,  # zenoh loads a native library: only when asked
            )

            self._mocap = VirtualMocap(f"cf{1 + c.instance}", c.zenoh_config, seed=c.seed)

    def announce(self) -> str:
        return f"{EMULATE_READY} instance {self.config.instance} crtp udp://127.0.0.1:{self.config.port}"

    def _send(self, packets: list[Packet], addr) -> None:
        if addr is None:
            return
        for pk in packets:
            try:
                self.sock.sendto(pk.encode(), addr)
                self.packets_out += 1
            except OSError as exc:
                self._lost(exc)
                return  # the client went away; cflib reconnects with a new socket

    def _read(self) -> None:
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = self.sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                self._lost(exc)  # ICMP port unreachable of an earlier send
                continue
            self.packets_in += 1
            if not self._link_of(addr):
                self.refused += 1
                continue
            pk = decode(data)
            if pk is None:
                self._send_raw(null_packet(), addr)
                continue
            self._send(self.vehicle.handle(pk), addr)

    def _lost(self, exc: OSError) -> None:
        self._drain_errors()
        if exc.errno == errno.ECONNREFUSED:
            self.client = None  # we only send to the link: its port is closed, the link is free

    def _drain_errors(self) -> None:
        """Empty the socket's error queue (IP_RECVERR): its ICMP reports count against the receive buffer."""
        for _ in range(MAX_DATAGRAMS):
            try:
                self.sock.recvmsg(64, 256, socket.MSG_ERRQUEUE)
            except OSError:
                return

    def _link_of(self, addr) -> bool:
        """Return True if ``addr`` is the link (taking it when free); False for any other sender while it is held."""
        now = time.monotonic()
        if addr != self.client and self.client is not None and now - self._client_heard < LINK_QUIET_S:
            if not self._client_gone(self.client):
                return False
        self.client, self._client_heard = addr, now
        return True

    def _client_gone(self, client: tuple[str, int]) -> bool:
        """Return True if the link ``client``'s port is closed: on loopback a null packet to it is refused at once
        (ICMP)."""
        self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)  # clear an older error first
        try:
            self.sock.sendto(null_packet(), client)
        except OSError as exc:
            return exc.errno == errno.ECONNREFUSED
        gone = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == errno.ECONNREFUSED
        self._drain_errors()
        return gone

    def _send_raw(self, raw: bytes, addr) -> None:
        try:
            self.sock.sendto(raw, addr)
            self.packets_out += 1
        except OSError:
            pass

    def run(self, stop: Callable[[], bool]) -> ServerTiming:
        """Run until ``stop()`` (checked every cycle) or ``duration_s`` of vehicle time; return the timing."""
        c, v = self.config, self.vehicle
        ticks = int(round(v.t * TICK_HZ))
        t_start = ticks
        end = None if c.duration_s is None else ticks + int(round(c.duration_s * TICK_HZ))
        sched = WallSchedule(c.speed, ticks, TICK_HZ)
        events = Events(ticks, COMMANDER_TICKS, self._mocap.model.rate_hz if self._mocap else None, tick_hz=TICK_HZ)
        while not stop():
            now = time.monotonic()
            sched.woke(now)
            self._read()
            target = sched.target(now, ticks, end)
            while ticks < target:
                nxt = events.next_stop(ticks, target)
                if nxt > ticks:
                    v.sim.step(nxt - ticks)
                    ticks = nxt
                if self._mocap is not None and events.mocap_due(ticks):
                    st = v.sim.state()
                    self._mocap.maybe_publish(v.t + 1e-9, st.pos, st.quat)
                if ticks % COMMANDER_TICKS == 0:
                    self._send(v.tick(), self.client)
            if end is not None and ticks >= end:
                break
            sched.wait(now, ticks, [self.sock.fileno()], self._read)
        p50, p99, _ = sched.lateness_ms()
        return ServerTiming(p50, p99, sched.slips, (ticks - t_start) / TICK_HZ,
                            time.monotonic() - sched.started, self.packets_in, self.packets_out)

    def close(self) -> None:
        self.sock.close()
        if self._mocap is not None:
            self._mocap.close()
            self._mocap = None
