"""``session.tlog``: every MAVLink message both ways, in the standard tlog format MAVProxy and pymavlink read.

Each record is 8 bytes of big-endian microseconds since the Unix epoch and the
raw packet. Flushed at least every ``FLUSH_S`` so a kill -9 loses little.
A write error (a full disk) never reaches the sending or receiving thread:
the file stops there, keeps what it wrote and says why in ``error``
(``AppendFile``, which telemetry.csv is written through too).
"""

from __future__ import annotations

import os
import struct
import threading
import time
from typing import Any

from trajectories.files import abandon_after_write_error

FLUSH_S = 1.0  # s: a kill -9 loses at most this much of the file


class AppendFile:
    """An append-only file flushed every ``FLUSH_S``, safe to write from several threads; stops at a write error."""

    def __init__(self, path: str | os.PathLike, mode: str = "wb") -> None:
        self._lock = threading.Lock()
        self.path = os.fspath(path)
        self._fh: Any = open(path, mode) if "b" in mode else open(path, mode, encoding="utf-8", newline="")
        self._flushed = time.monotonic()
        self.error: str | None = None  # the write error that stopped the file ("session.tlog: No space left...")
        self.appended = 0  # append calls whose data was taken

    def append(self, data: bytes | str, flush: bool = False) -> bool:
        """Append ``data`` (flushed now if ``flush``, else within FLUSH_S); False once the file has stopped."""
        with self._lock:
            if self._fh is None:
                return False
            try:
                self._fh.write(data)
                self.appended += 1
                now = time.monotonic()
                if flush or now - self._flushed >= FLUSH_S:
                    self._fh.flush()
                    self._flushed = now
            except OSError as exc:
                self.error = abandon_after_write_error(self._fh, os.path.basename(self.path), exc)
                self._fh = None
                return False
            return True

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._fh is None:
                return
            try:
                self._fh.close()  # flushes
            except OSError as exc:
                self.error = abandon_after_write_error(self._fh, os.path.basename(self.path), exc)
            self._fh = None


class Tlog(AppendFile):
    """An append-only tlog file, safe to write from the send and receive threads."""

    def write(self, packet: bytes) -> None:
        """Append one packet stamped now."""
        self.append(struct.pack(">Q", time.time_ns() // 1000) + bytes(packet))
