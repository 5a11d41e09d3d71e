"""Where the measured vehicle position comes from: mocap (``hil.mocap_feed``) or the vehicle's own telemetry.

The session scores and settles on ``measured_at``: the newest sample carried
forward with its velocity to the instant asked for, at most
``EXTRAPOLATE_MAX_S`` (a measurement is never extrapolated far).
"""

from __future__ import annotations

from typing import Protocol

from hil.vehicle import Vehicle

Vec3 = tuple[float, float, float]
EXTRAPOLATE_MAX_S = 0.05  # s: a measurement is carried forward with its velocity at most this far


class Measurement(Protocol):
    """A source of the measured vehicle position (mocap or vehicle telemetry)."""

    def latest(self) -> tuple[float, Vec3, Vec3 | None] | None:
        """Return (session time of the sample s, position m, velocity m/s or None), or None if none yet."""


class VehicleMeasurement:
    """The vehicle's own LOCAL_POSITION_NED (already z-up in the client), stamped with its time_boot_ms."""

    def __init__(self, client: Vehicle) -> None:
        self.client = client

    def latest(self) -> tuple[float, Vec3, Vec3 | None] | None:
        s = self.client.status()
        if s.pos_zup is None:
            return None
        return s.position_boot_ms / 1000.0, s.pos_zup, s.vel_zup


def measured_at(source: Measurement, now: float) -> Vec3 | None:
    """Return the position (m) of ``source`` at session time ``now``, extrapolated; None before any sample."""
    got = source.latest()
    if got is None:
        return None
    t_s, p, v = got
    dt = min(max(now - t_s, 0.0), EXTRAPOLATE_MAX_S)
    if v is None or dt == 0.0:
        return p
    return (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)
