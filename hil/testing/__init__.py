"""An emulated vehicle for your own tests and scripts: `hil emulate` on a free instance, stopped afterwards.

    from hil.testing import emulated_vehicle

    with emulated_vehicle(speed=5) as vehicle:
        ...  # connect MAVSDK to vehicle.url ("udpin://0.0.0.0:14540+N"), pymavlink to vehicle.mavlink_url

With pytest the same comes as the ``emulated_vehicle`` fixture (``hil.testing.plugin``,
registered through the ``pytest11`` entry point when kickflight is installed).

A free instance is one nobody listens on or sends from (``firmware_model.wire.ports``: PX4 SITL's
14540+N, 14580+N, 18570+N, the CRTP port 19850+N, the zenoh fabric's two TCP ports), held by an exclusive
``flock`` on a file in a directory private to the user and network namespace while in use, so parallel
test workers (pytest-xdist), concurrent CI jobs of one user and this project's own suite (tests/instances.py
allocates from here) never share a vehicle. Instance 10 is skipped (14540+10 is the GCS port 14550).

A free lock is not enough: a socket a test left open (a pymavlink connection never closed lives on until
garbage collection) holds its instance's port after the lock is gone, so an instance is handed out only when
its ports can also be bound; one that cannot is passed over.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from firmware_model.wire.ports import MAX_INSTANCE, ports
from firmware_model.wire.ready import EMULATE_READY
from hil.fly.children import Child, emulator_argv
from trajectories.errors import InputError

INSTANCES = tuple(n for n in range(0, MAX_INSTANCE + 1) if n != 10)  # 14540+40 is instance 0's vehicle port 14580
READY_TIMEOUT_S = 120.0  # s: a cold numba cache compiles the flight stack first


@dataclass(frozen=True)
class EmulatedVehicle:
    """A running `hil emulate`: where to reach it."""

    instance: int
    speed: float  # vehicle seconds per wall second
    log: Path  # the emulator's stdout and stderr

    @property
    def url(self) -> str:
        """MAVSDK's connection URL (the vehicle sends to this port, as PX4 SITL's instance N)."""
        return f"udpin://0.0.0.0:{14540 + self.instance}"

    @property
    def mavlink_url(self) -> str:
        """pymavlink's (and `hil fly --vehicle`'s) form of the same URL."""
        return f"udpin:0.0.0.0:{14540 + self.instance}"

    @property
    def sysid(self) -> int:
        """The vehicle's MAVLink system id."""
        return 1 + self.instance


def bindable(udp: Iterable[int], tcp: Iterable[int] = ()) -> bool:
    """True when every UDP port in ``udp`` and every TCP port in ``tcp`` can be bound on all interfaces now.

    A TCP port in TIME_WAIT counts as free (SO_REUSEADDR): only a listener makes it busy.
    """
    probes = [(socket.SOCK_DGRAM, port) for port in udp] + [(socket.SOCK_STREAM, port) for port in tcp]
    for kind, port in probes:
        probe = socket.socket(socket.AF_INET, kind)
        try:
            if kind == socket.SOCK_STREAM:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(("0.0.0.0", port))
        except OSError:
            return False
        finally:
            probe.close()
    return True


def ports_free(n: int) -> bool:
    """True when nobody holds instance ``n``'s UDP ports, nor listens on its zenoh fabric ports."""
    p = ports(n)
    return bindable((p.api_target, p.api_local, p.gcs_local, p.crtp), (p.fabric_host, p.fabric_emulator))


def lock_dir() -> Path:
    """The directory of the instance lock files: one per user and network namespace (`unshare -n` runs apart)."""
    try:
        ns = os.stat("/proc/self/ns/net").st_ino
    except OSError:
        ns = 0
    d = Path(tempfile.gettempdir()) / f"kickflight-instances-{os.getuid()}-{ns}"
    d.mkdir(exist_ok=True)
    return d


@contextlib.contextmanager
def held_instance(pool: Sequence[int] = INSTANCES) -> Iterator[int]:
    """Yield a free instance number of ``pool``, held (lock file) until the block exits; InputError if none is."""
    d = lock_dir()
    for n in pool:
        fh = open(d / f"{n}.lock", "w")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            continue
        if not ports_free(n):
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
            continue
        try:
            yield n
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
            fh.close()
        return
    raise InputError(f"no free emulator instance among {pool[0]}-{pool[-1]} (their ports are all in use)")


@contextlib.contextmanager
def emulated_vehicle(*, speed: float = 1.0, controller: str = "pid", args: tuple[str, ...] = (),
                     instance: int | None = None) -> Iterator[EmulatedVehicle]:
    """Start `hil emulate` (on ``instance``, or a free one), yield it once ready, stop it on exit.

    ``args`` are more `hil emulate` options (a profile, fault flags...). FlightAborted if it does not start.
    """

    held = held_instance() if instance is None else contextlib.nullcontext(instance)
    with held as n, tempfile.TemporaryDirectory(prefix="kickflight-emulated-") as tmp:
        log = Path(tmp) / "emulator.log"
        argv = emulator_argv(instance=n, speed=float(speed), controller=controller, extra=args)
        child = Child("the emulated vehicle", argv, log, EMULATE_READY)
        try:
            child.wait_ready(READY_TIMEOUT_S)
            yield EmulatedVehicle(instance=n, speed=speed, log=log)
        finally:
            child.stop()
