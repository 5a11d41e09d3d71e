"""`hil gateway` in front of the in-process emulated Crazyflie: start it, fly it, measure the touchdown; and a
radio between the two that a test can take out of range.
"""

from __future__ import annotations

import contextlib
import math
import selectors
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

from crtp_support import crtp_server
from emulate_harness import RCVBUF_BYTES, command, send_setpoint, set_mode, wait_for
from pymavlink import mavutil

from firmware_model.crtp.packet import PORT_SETPOINT_GENERIC, PORT_SETPOINT_HL
from firmware_model.wire.ports import ports
from firmware_model.wire.px4 import Px4Mode
from firmware_model.wire.ready import GATEWAY_READY
from hil.fly.children import gateway_argv

M = mavutil.mavlink
NAN = float("nan")
FALL_MPS = 0.5  # touchdown faster than this is a fall (issue 21: 3.9 m/s when SIGTERM cut the motors at 1 m)


@contextlib.contextmanager
def gateway(instance: int, cache: str, listen: bool = True, crazyflie: str | None = None):
    """Yield (CRTP server, gateway process, pymavlink connection or None) for a gateway in front of the emulator.

    ``crazyflie``: the cflib URI the gateway connects to (default the emulator's own port; a ``Radio``'s uri)."""
    with crtp_server(instance) as server:
        gw = subprocess.Popen(gateway_argv(crazyflie=crazyflie or ports(instance).crtp_uri, instance=instance,
                                           extra=["--cache", cache]),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        conn = None
        try:
            assert gw.stdout.readline().startswith(GATEWAY_READY)
            if not listen:
                yield server, gw, None
                return
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports(instance).api_target}", source_system=245,
                                              source_component=190, dialect="common")
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)  # the test reads it in bursts
            assert conn.wait_heartbeat(timeout=10) is not None
            conn.target_system, conn.target_component = 1 + instance, 1
            yield server, gw, conn
        finally:
            if conn is not None:
                conn.close()
            if gw.poll() is None:
                gw.send_signal(signal.SIGINT)
                gw.send_signal(signal.SIGINT)
            gw.wait(10)


def until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.005)


def take_off(conn, v) -> None:
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    until(lambda: v.sim.state().pos[2] > 0.9, 15.0, "no takeoff to 1 m")


@contextlib.contextmanager
def moving_target_host(conn, ax: float, ay: float, az: float) -> Iterator[threading.Event]:
    """A host thread streaming a moving target at 50 Hz (x ax sin 1.5t, y ay sin t, up 1 m + az sin 2t), put in
    OFFBOARD once it streams; yields its stop event, and stops it on exit. It goes on through a landing."""
    done = threading.Event()

    def host() -> None:
        t0 = time.monotonic()
        while not done.is_set():
            t = time.monotonic() - t0
            send_setpoint(conn, ax * math.sin(1.5 * t), ay * math.sin(t), -(1.0 + az * math.sin(2.0 * t)))
            time.sleep(0.02)

    th = threading.Thread(target=host, daemon=True)
    th.start()
    try:
        time.sleep(0.5)
        assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
        yield done
    finally:
        done.set()
        th.join(2)


def touchdown_speed(v, timeout_s: float) -> float:
    """Return the largest downward speed (m/s, truth) within the last 5 cm above the floor before it touches down."""
    ground = v.sim.params.ground_z
    end, fastest = time.monotonic() + timeout_s, 0.0
    while time.monotonic() < end:
        st = v.sim.state()
        if st.pos[2] - ground < 0.05:
            fastest = max(fastest, -st.vel[2])
        if st.pos[2] - ground < 0.002:
            return fastest
        time.sleep(0.002)
    raise AssertionError(f"not down within {timeout_s:g} s: z = {v.sim.state().pos[2]:.2f} m")


def disarmed(conn, timeout_s: float) -> bool:
    hb = wait_for(conn, lambda m: m.get_srcComponent() == 1 and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                  "HEARTBEAT", timeout_s)
    return hb is not None


@dataclass
class Sent:
    """One CRTP packet the gateway sent through the radio: monotonic s, port, channel, first data byte (-1: none),
    and whether the radio carried it."""

    t: float
    port: int
    channel: int
    kind: int
    carried: bool

    @property
    def low_level(self) -> bool:
        """A low-level setpoint (generic port 7, channel 0: stop, position, fullState ...)."""
        return self.port == PORT_SETPOINT_GENERIC and self.channel == 0

    @property
    def high_level(self) -> bool:
        return self.port == PORT_SETPOINT_HL and self.channel == 0


@dataclass
class Radio:
    """The radio between the gateway's cflib (``uri``) and the emulated Crazyflie: a UDP relay, one CRTP packet per
    datagram both ways, that ``cut()`` takes out of range (nothing passes either way; the Crazyflie flies on, on
    its own watchdog) and ``restore()`` brings back. ``sent`` records every packet from the gateway."""

    crtp_port: int
    sent: list[Sent] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._near = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the gateway's side
        self._near.bind(("127.0.0.1", 0))
        self._far = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the Crazyflie's side
        self._far.connect(("127.0.0.1", self.crtp_port))
        self._gateway: tuple[str, int] | None = None
        self._up = threading.Event()
        self._up.set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._relay, name="radio", daemon=True)
        self._thread.start()

    @property
    def uri(self) -> str:
        return f"udp://127.0.0.1:{self._near.getsockname()[1]}"

    def cut(self) -> float:
        """Take the radio out of range now; return the monotonic time."""
        self._up.clear()
        return time.monotonic()

    def restore(self) -> float:
        """Bring the radio back now; return the monotonic time."""
        self._up.set()
        return time.monotonic()

    def _relay(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._near, selectors.EVENT_READ)
        sel.register(self._far, selectors.EVENT_READ)
        while not self._stop.is_set():
            for key, _ in sel.select(0.05):
                try:
                    if key.fileobj is self._near:
                        data, self._gateway = self._near.recvfrom(64)
                        up = self._up.is_set()
                        self.sent.append(Sent(time.monotonic(), data[0] >> 4, data[0] & 3,
                                              data[1] if len(data) > 1 else -1, up))
                        if up:
                            self._far.send(data)
                    else:
                        data = self._far.recv(64)
                        if self._up.is_set() and self._gateway is not None:
                            self._near.sendto(data, self._gateway)
                except OSError:  # ICMP port unreachable of an earlier datagram: that side is gone (for now)
                    continue
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self._near.close()
        self._far.close()


@contextlib.contextmanager
def radio(instance: int) -> Iterator[Radio]:
    """Yield a ``Radio`` to instance ``instance``'s emulated Crazyflie; closed afterwards."""
    r = Radio(ports(instance).crtp)
    try:
        yield r
    finally:
        r.close()
