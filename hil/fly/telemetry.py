"""telemetry.csv: the raw telemetry of a flight, one row per sample at its native rate.

Rows come from the vehicle (``source=vehicle``: one per LOCAL_POSITION_NED,
with the newest attitude, mode, armed flag and landed state; and a last one at
close when the vehicle's mode, armed flag or landed state changed after the last
LOCAL_POSITION_NED, so the file ends on the state the host left the vehicle in) and, with
``--mocap zenoh``, from the mocap bridge (``source=mocap``: one per filtered
state sample). Positions in the lab frame (z up, m, m/s), converted from
NED by ``firmware_model.wire.frames`` in the MAVLink client. The file is written
incrementally and flushed at least once a second, so after a kill -9 it is a
valid CSV up to the last second (a torn last line is at most one row). A
write error (a full disk) stops the file there, never the thread writing it:
``error`` says why.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

from hil.vehicle.interface import VehicleStatus
from hil.vehicle.tlog import AppendFile

COLUMNS = ("host_t", "vehicle_t", "source", "x", "y", "z", "vx", "vy", "vz",
           "qw", "qx", "qy", "qz", "mode", "armed", "landed_state")


def _f(v: float | None) -> str:
    return "" if v is None else f"{v:.6f}"


class TelemetryWriter:
    """Appends telemetry rows to ``path``; safe to call from the receive thread and the main thread."""

    def __init__(self, path: str | Path, t0_monotonic: float) -> None:
        self.path = Path(path)
        self.t0 = t0_monotonic
        self._file = AppendFile(self.path, "w")
        self._file.append(",".join(COLUMNS) + "\n", flush=True)
        self._state: tuple | None = None  # (mode, armed, landed_state) of the last vehicle row

    @property
    def rows(self) -> int:
        """Rows written so far (the header not counted)."""
        return max(0, self._file.appended - 1)

    @property
    def error(self) -> str | None:
        """The write error that stopped the file (e.g. "telemetry.csv: No space left on device"), or None."""
        return self._file.error

    def _write(self, fields: Sequence[str]) -> None:
        self._file.append(",".join(fields) + "\n")

    def vehicle(self, wall: float, status: VehicleStatus) -> None:
        """Append a vehicle row from the status just updated by a LOCAL_POSITION_NED at host time ``wall``."""
        pos = status.pos_zup or (None, None, None)
        vel = status.vel_zup or (None, None, None)
        q = status.quat_zup or (None, None, None, None)
        mode = status.mode_name or str(status.custom_mode)
        self._state = (mode, status.armed, status.landed_state)
        self._write([f"{wall - self.t0:.6f}", f"{status.position_boot_ms / 1000.0:.3f}", "vehicle",
                     *map(_f, pos), *map(_f, vel), *map(_f, q), mode, str(int(status.armed)),
                     str(status.landed_state)])

    def mocap(self, wall: float, t_source: float, pos: Sequence[float], vel: Sequence[float] | None) -> None:
        """Append a mocap row (bridge state at source time ``t_source``, received at host time ``wall``)."""
        v = vel if vel is not None else (None, None, None)
        self._write([f"{wall - self.t0:.6f}", f"{t_source:.6f}", "mocap", *map(_f, pos), *map(_f, v),
                     "", "", "", "", "", "", ""])

    def close(self, final: VehicleStatus | None = None) -> None:
        """Flush and close the file; ``final``: the vehicle's last status (its link closed), written as a last row
        when its mode, armed flag or landed state is not the last row's (a disarm heard after the last position)."""
        if final is not None and self._state is not None:
            mode = final.mode_name or str(final.custom_mode)
            if (mode, final.armed, final.landed_state) != self._state:
                self.vehicle(time.monotonic(), final)
        self._file.close()
