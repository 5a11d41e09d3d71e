"""Emulator instance numbers for tests, handed out so that no two live tests share a port.

Instance N owns the ports of ``firmware_model.wire.ports.ports(N)``: PX4 SITL's 14540+N (API), 14580+N
(vehicle side), 18570+N (GCS side), the CRTP port 19850+N and two zenoh fabric ports. Instance 10 is never handed
out (14540+10 is the GCS port 14550 every emulator sends to), nor anything from 40 up (14540+40 is
instance 0's vehicle port). A number is held by an exclusive ``flock`` on a file in a directory private
to this network namespace, so pytest-xdist workers, and test runs in other namespaces, never clash.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

POOL = tuple(n for n in range(11, 40))


def _lock_dir() -> Path:
    try:
        ns = os.stat("/proc/self/ns/net").st_ino
    except OSError:
        ns = 0
    d = Path(tempfile.gettempdir()) / f"kickflight-instances-{os.getuid()}-{ns}"
    d.mkdir(exist_ok=True)
    return d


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
        try:
            yield n
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()
        return
    raise RuntimeError(f"all emulator instances {POOL[0]}-{POOL[-1]} are in use")
