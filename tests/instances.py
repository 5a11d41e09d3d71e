"""Emulator instance numbers for this suite: hil.testing's allocator (one owner) over instances 11-39.

Instance N owns the ports of ``firmware_model.wire.ports.ports(N)``. The suite leaves 0-9 to emulators a
developer runs by hand beside it (``hil emulate`` defaults to instance 0); 10 is never handed out (14540+10 is
the GCS port 14550). Tests, the ``emulated_vehicle`` fixture of users' suites and pytest-xdist workers all
lock in ``hil.testing.lock_dir()``, so none of them shares a port with another.
"""

from __future__ import annotations

import contextlib
import fcntl
from collections.abc import Iterator

from hil.testing import held_instance as _held
from hil.testing import lock_dir

POOL = tuple(range(11, 40))


def held_instance() -> contextlib.AbstractContextManager[int]:
    """A free instance number of POOL, held until the block exits."""
    return _held(POOL)


@contextlib.contextmanager
def flight_slot(alone: bool) -> Iterator[None]:
    """Hold the flights' lock: shared (flights may overlap each other), or exclusive (``alone``: no other flight).

    Taken exclusively by the flights on the mocap bridge (a process in the vehicle's loop that lockstep does not
    wait for) and by the real-time flights on the default estimate timeout (tests/conftest.py). The lock lives
    beside the instance locks. flock alone would starve an exclusive taker while shared ones keep coming (three
    workers flying in turn never leave the lock free: seen, a 3 s flight waited 180 s), so every taker passes a
    turnstile first, and the exclusive one holds it while it waits: no new flight starts until it has flown.
    """
    directory = lock_dir()
    with open(directory / "flights.turnstile", "w") as turn, open(directory / "flights.lock", "w") as f:
        fcntl.flock(turn, fcntl.LOCK_EX)
        try:
            fcntl.flock(f, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            if not alone:
                fcntl.flock(turn, fcntl.LOCK_UN)  # through the turnstile: the next taker may come
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(turn, fcntl.LOCK_UN)
