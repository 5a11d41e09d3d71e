"""telemetry.csv: the raw telemetry of a flight, one row per sample at its native rate.

Rows come from the vehicle (``source=vehicle``: one per LOCAL_POSITION_NED,
with the newest attitude, mode, armed flag and landed state) and, with
``--mocap zenoh``, from the mocap bridge (``source=mocap``: one per filtered
state sample). Positions in the lab frame (z up, m, m/s), converted from
NED by ``firmware_model.wire.frames`` in the MAVLink client. The file is written
incrementally and flushed at least once a second, so after a kill -9 it is a
valid CSV up to the last second (a torn last line is at most one row).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Sequence, TextIO

from hil.vehicle.interface import VehicleStatus

COLUMNS = ("host_t", "vehicle_t", "source", "x", "y", "z", "vx", "vy", "vz",
           "qw", "qx", "qy", "qz", "mode", "armed", "landed_state")
FLUSH_S = 1.0  # s between flushes: what a kill -9 may lose


def _f(v: float | None) -> str:
    return "" if v is None else f"{v:.6f}"


class TelemetryWriter:
    """Appends telemetry rows to ``path``; safe to call from the receive thread and the main thread."""

    def __init__(self, path: str | Path, t0_monotonic: float) -> None:
        self.path = Path(path)
        self.t0 = t0_monotonic
        fh = open(self.path, "w", encoding="utf-8", newline="")
        fh.write(",".join(COLUMNS) + "\n")
        fh.flush()
        self._fh: TextIO | None = fh
        self._lock = threading.Lock()
        self._flushed = time.monotonic()
        self.rows = 0

    def _write(self, fields: Sequence[str]) -> None:
        with self._lock:
            if self._fh is None:
                return
            self._fh.write(",".join(fields) + "\n")
            self.rows += 1
            now = time.monotonic()
            if now - self._flushed >= FLUSH_S:
                self._fh.flush()
                self._flushed = now

    def vehicle(self, wall: float, status: VehicleStatus) -> None:
        """Append a vehicle row from the status just updated by a LOCAL_POSITION_NED at host time ``wall``."""
        pos = status.pos_zup or (None, None, None)
        vel = status.vel_zup or (None, None, None)
        q = status.quat_zup or (None, None, None, None)
        mode = status.mode_name or str(status.custom_mode)
        self._write([f"{wall - self.t0:.6f}", f"{status.position_boot_ms / 1000.0:.3f}", "vehicle",
                     *map(_f, pos), *map(_f, vel), *map(_f, q), mode, str(int(status.armed)),
                     str(status.landed_state)])

    def mocap(self, wall: float, t_source: float, pos: Sequence[float], vel: Sequence[float] | None) -> None:
        """Append a mocap row (bridge state at source time ``t_source``, received at host time ``wall``)."""
        v = vel if vel is not None else (None, None, None)
        self._write([f"{wall - self.t0:.6f}", f"{t_source:.6f}", "mocap", *map(_f, pos), *map(_f, v),
                     "", "", "", "", "", "", ""])

    def close(self) -> None:
        """Flush and close the file."""
        with self._lock:
            if self._fh is not None:
                self._fh.flush()
                self._fh.close()
                self._fh = None
