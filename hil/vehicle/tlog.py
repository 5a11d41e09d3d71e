"""``session.tlog``: every MAVLink message both ways, in the standard tlog format MAVProxy and pymavlink read.

Each record is 8 bytes of big-endian microseconds since the Unix epoch and the
raw packet. Flushed at least every ``FLUSH_S`` so a kill -9 loses little.
"""

from __future__ import annotations

import os
import struct
import threading
import time
from typing import BinaryIO

FLUSH_S = 1.0  # s: a kill -9 loses at most this much of the tlog


class Tlog:
    """An append-only tlog file, safe to write from the send and receive threads."""

    def __init__(self, path: str | os.PathLike) -> None:
        self._lock = threading.Lock()
        self._fh: BinaryIO | None = open(path, "wb")
        self._flushed = time.monotonic()

    def write(self, packet: bytes) -> None:
        """Append one packet stamped now."""
        usec = time.time_ns() // 1000
        with self._lock:
            if self._fh is None:
                return
            self._fh.write(struct.pack(">Q", usec) + bytes(packet))
            now = time.monotonic()
            if now - self._flushed >= FLUSH_S:
                self._fh.flush()
                self._flushed = now

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()
                self._fh.close()
                self._fh = None
