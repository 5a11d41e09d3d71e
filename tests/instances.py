"""Emulator instance numbers for tests, handed out so that no two live tests share a port.

Instance N owns the ports of ``firmware_model.wire.ports.ports(N)``: PX4 SITL's 14540+N (API), 14580+N
(vehicle side), 18570+N (GCS side), the CRTP port 19850+N and two zenoh fabric ports. Instance 10 is never handed
out (14540+10 is the GCS port 14550 every emulator sends to), nor anything from 40 up (14540+40 is
instance 0's vehicle port). A number is held by an exclusive ``flock`` on a file in a directory private
to this network namespace, so pytest-xdist workers, and test runs in other namespaces, never clash.

A free lock is not enough: a socket a test left open (a pymavlink connection never closed lives on in its
xdist worker until garbage collection) holds its instance's port after the lock is gone, and the next
`hil fly` there refuses the port ("already in use"; seen once the flights ran beside the rest). So an
instance is handed out only when its ports can also be bound; one that cannot is passed over.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from hil.testing import bindable

POOL = tuple(n for n in range(11, 40))


def _lock_dir() -> Path:
    try:
        ns = os.stat("/proc/self/ns/net").st_ino
    except OSError:
        ns = 0
    d = Path(tempfile.gettempdir()) / f"kickflight-instances-{os.getuid()}-{ns}"
    d.mkdir(exist_ok=True)
    return d


def _ports_free(n: int) -> bool:
    """True when nobody holds instance ``n``'s UDP ports, nor listens on its zenoh fabric ports."""
    from firmware_model.wire.ports import ports

    p = ports(n)
    return bindable((p.api_target, p.api_local, p.gcs_local, p.crtp), (p.fabric_host, p.fabric_emulator))


@contextlib.contextmanager
def held_instance() -> Iterator[int]:
    """Yield a free instance number, held until the block exits."""
    d = _lock_dir()
    for n in POOL:
        f = open(d / f"{n}.lock", "w")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            continue
        if not _ports_free(n):
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
            continue
        try:
            yield n
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError(f"all emulator instances {POOL[0]}-{POOL[-1]} are in use")


@contextlib.contextmanager
def flight_slot(alone: bool) -> Iterator[None]:
    """Hold the flights' lock: shared (flights may overlap each other), or exclusive (``alone``: no other flight).

    Any number of `hil fly` sessions may run at once across the xdist workers; the few whose assertions
    measure the flight itself against a reference (tracking within a factor of the simulation, a real-time
    session with the default 0.2 s estimate timeout) take it exclusively, so the other worker's flights do
    not starve them. The lock lives beside the instance locks (one per network namespace).
    """
    with open(_lock_dir() / "flights.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
