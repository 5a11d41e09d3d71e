"""Pre-flight checks of `hil fly`: what must hold before the host arms a vehicle.

As QGroundControl and MAVSDK's health checks read them from the telemetry:
the vehicle ready to arm (MAV_STATE STANDBY/ACTIVE), no enabled sensor
unhealthy in SYS_STATUS, a position estimate arriving (LOCAL_POSITION_NED,
which PX4 and the emulator stop sending while the estimate is invalid), with
mocap the vision-position sensor healthy (SYS_STATUS bit 128), and not
already armed (someone else is flying it). The session also needs the
vehicle's clock rate measured before it picks how to follow it.
"""

from __future__ import annotations

from firmware_model.wire.mavlink import MAV_STATE_ACTIVE, MAV_STATE_STANDBY
from firmware_model.wire.mavlink import SENSOR_VISION_POSITION as VISION_POSITION
from hil.vehicle.interface import VehicleStatus

ESTIMATE_MAX_AGE_S = 0.5  # s (vehicle time): older than this, the estimate is not "arriving"


def preflight_problems(s: VehicleStatus, now: float, *, require_vision: bool) -> list[str]:
    """Return what keeps the vehicle from being armed now (session time ``now``, s); empty when ready."""
    problems: list[str] = []
    if s.system_status not in (MAV_STATE_STANDBY, MAV_STATE_ACTIVE):
        problems.append(f"vehicle state is MAV_STATE {s.system_status}, not STANDBY")
    if s.sys_status_wall:
        bad = s.sensors_present & s.sensors_enabled & ~s.sensors_health
        if bad & ~VISION_POSITION:
            problems.append(f"unhealthy sensors (SYS_STATUS bits {bad & ~VISION_POSITION:#x})")
        if require_vision and not (s.sensors_health & s.sensors_enabled & VISION_POSITION):
            problems.append("vision position unhealthy (SYS_STATUS bit 128): mocap is not reaching the vehicle")
    elif require_vision:
        problems.append("no SYS_STATUS from the vehicle yet")
    if s.pos_zup is None or now - s.position_boot_ms / 1000.0 > ESTIMATE_MAX_AGE_S:
        problems.append("no position estimate (LOCAL_POSITION_NED not arriving)")
    if s.armed:
        problems.append("the vehicle is already armed")
    return problems
