"""`hil fly` and the emulated vehicle in one process, over an in-memory MAVLink link (no process, no socket).

``in_process_vehicle`` runs ``firmware_model.px4.vehicle.Vehicle`` (the core, the MAVLink handlers, the links
with their injected loss and latency, the loop of ``firmware_model.loop``) in a thread, its two links on
in-memory datagram endpoints instead of UDP ports, and points ``hil.vehicle.client``'s connection there: a
`hil fly --vehicle udpout:...` run in the test's process (``fly_in_process``) then talks to it as to a vehicle
over UDP, frame for frame. Wake-ups go through pipes, so both sides still ``select`` as they do on sockets.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections import deque
from collections.abc import Iterator
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

import hil.vehicle.client  # noqa: E402
from firmware_model.px4.lockstep import SetpointLockstep  # noqa: E402
from firmware_model.px4.vehicle import Vehicle, VehicleConfig  # noqa: E402
from firmware_model.wire import mavlink  # noqa: E402
from hil.fly.flight import FlyOptions, FlyResult, fly  # noqa: E402

HOST = ("127.0.0.1", 14540)  # the address the vehicle sees the host at (the API port of instance 0)
URL = "udpout:127.0.0.1:14580"  # what `hil fly --vehicle` is given (udpout: no udpin port probe)
LOCKSTEP_BACKLOG = 8  # datagrams the host may leave unread before vehicle time stops (a few ticks' telemetry)


class _Queue:
    """Datagrams one way, with a pipe that is readable while any wait (for select)."""

    def __init__(self) -> None:
        self._items: deque[bytes] = deque()
        self._lock = threading.Lock()
        self.read_fd, self._write_fd = os.pipe()
        os.set_blocking(self.read_fd, False)
        self.closed = False

    def put(self, data: bytes) -> None:
        with self._lock:
            if self.closed:
                return
            self._items.append(bytes(data))
            os.write(self._write_fd, b"x")

    def backlog(self) -> int:
        """Return how many datagrams wait to be read."""
        return len(self._items)

    def get(self) -> bytes | None:
        with self._lock:
            if not self._items:
                return None
            with contextlib.suppress(BlockingIOError):
                os.read(self.read_fd, 1)
            return self._items.popleft()

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                os.close(self._write_fd)
                os.close(self.read_fd)


class VehicleEnd:
    """The vehicle's side of one link: what ``MavlinkLink`` uses of a UDP socket."""

    def __init__(self, to_host: _Queue | None, from_host: _Queue) -> None:
        self._out, self._in = to_host, from_host

    def sendto(self, buf: bytes, addr: tuple[str, int]) -> int:
        if self._out is not None and addr == HOST:
            self._out.put(buf)
        return len(buf)

    def recvfrom(self, size: int) -> tuple[bytes, tuple[str, int]]:
        data = self._in.get()
        if data is None:
            raise BlockingIOError
        return data[:size], HOST

    def fileno(self) -> int:
        return self._in.read_fd

    def close(self) -> None:
        """The vehicle loop closes its links on exit; the queues are closed by ``in_process_vehicle``."""


class HostConnection(mavutil.mavfile):
    """The host's pymavlink connection on the in-memory link (what ``mavutil.mavlink_connection`` returns)."""

    def __init__(self, to_vehicle: _Queue, from_vehicle: _Queue) -> None:
        self._out, self._in = to_vehicle, from_vehicle
        super().__init__(from_vehicle.read_fd, URL, source_system=mavlink.GCS_SYSID,
                         source_component=mavlink.GCS_COMPID)

    def recv(self, n: int | None = None) -> bytes:
        return self._in.get() or b""

    def write(self, buf: bytes) -> None:
        self._out.put(buf)

    def close(self) -> None:
        """Nothing to release: the queues belong to ``in_process_vehicle``."""


class Lockstep:
    """The lockstep rule of the in-process vehicle: vehicle time stands still while the host has not read what the
    vehicle sent, and, as `hil emulate --lockstep`, while its OFFBOARD setpoint stream is behind
    (``firmware_model.px4.lockstep``: a starved host slows the vehicle instead of missing deadlines)."""

    def __init__(self, vehicle: Vehicle, to_host: _Queue) -> None:
        self.to_host = to_host
        self.stream = SetpointLockstep(vehicle.core.commander, vehicle)

    def __call__(self) -> bool:
        return self.to_host.backlog() > LOCKSTEP_BACKLOG or self.stream()


@contextlib.contextmanager
def in_process_vehicle(monkeypatch, config: VehicleConfig | None = None) -> Iterator[Vehicle]:
    """Run the emulated vehicle in a thread on an in-memory link; `hil fly --vehicle URL` reaches it there."""
    config = config or VehicleConfig(speed=5.0)
    to_host, from_host, gcs_in = _Queue(), _Queue(), _Queue()
    vehicle = Vehicle(config, sockets=(VehicleEnd(to_host, from_host), VehicleEnd(None, gcs_in)),
                      hold=lambda: lockstep())
    lockstep = Lockstep(vehicle, to_host)
    host = HostConnection(from_host, to_host)
    monkeypatch.setattr(hil.vehicle.client, "open_quietly", lambda url, device, baud: host)
    stop = threading.Event()
    vehicle.announce()
    thread = threading.Thread(target=vehicle.run, args=(stop.is_set,), name="in-process-vehicle", daemon=True)
    thread.start()
    try:
        yield vehicle
    finally:
        stop.set()
        thread.join(10.0)
        vehicle.close()
        for q in (to_host, from_host, gcs_in):
            q.close()


def fly_in_process(out: Path, trial: str, log=None, **options) -> FlyResult:
    """Run `hil fly TRIAL --vehicle URL --out OUT` in this process (the host follows the vehicle's clock, as
    with any vehicle by URL); return its result. ``log`` gets every line `hil fly` prints."""
    lines: list[str] = []
    opts = FlyOptions(traj=trial, vehicle=URL, out=str(out), **options)
    return fly(opts, log=log or lines.append)
