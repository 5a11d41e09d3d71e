"""The vehicle's MAVLink telemetry folded into ``hil.vehicle.VehicleStatus`` (pure functions, NED -> z-up here).

Called by ``hil.mavlink_client``'s receive thread for every message of the
vehicle it follows; each returns a new immutable status.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from firmware_model.wire import frames, mavlink
from hil.dialect import Dialect
from hil.vehicle import VehicleStatus


def with_heartbeat(s: VehicleStatus, msg: Any, now: float, dialect: Dialect | None) -> VehicleStatus:
    """Return ``s`` updated by a HEARTBEAT received at monotonic ``now`` (mode decoded by ``dialect``)."""
    cm = int(msg.custom_mode)
    mode = dialect.mode_of(cm) if dialect is not None else None
    return replace(
        s, sysid=msg.get_srcSystem(), autopilot=int(msg.autopilot), heartbeat_wall=now, heartbeats=s.heartbeats + 1,
        custom_mode=cm, mode=mode, mode_name=dialect.mode_name(cm) if mode is not None else str(cm),
        armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), system_status=int(msg.system_status))


def with_telemetry(s: VehicleStatus, msg: Any, mtype: str, now: float) -> VehicleStatus:
    """Return ``s`` updated by one telemetry message of type ``mtype`` received at monotonic ``now``."""
    tb = getattr(msg, "time_boot_ms", None)
    if tb is not None and mtype != "SET_POSITION_TARGET_LOCAL_NED":
        s = replace(s, time_boot_ms=max(s.time_boot_ms, int(tb)))
    if mtype == "LOCAL_POSITION_NED":
        return replace(s, position_wall=now, position_boot_ms=int(msg.time_boot_ms),
                       pos_zup=frames.ned_to_zup(msg.x, msg.y, msg.z), vel_zup=frames.ned_to_zup(msg.vx, msg.vy, msg.vz))
    if mtype == "ATTITUDE_QUATERNION":
        return replace(s, quat_zup=frames.quat_ned_to_zup(msg.q1, msg.q2, msg.q3, msg.q4))
    if mtype == "EXTENDED_SYS_STATE":
        return replace(s, landed_state=int(msg.landed_state))
    if mtype == "SYS_STATUS":
        return replace(s, sensors_present=int(msg.onboard_control_sensors_present),
                       sensors_enabled=int(msg.onboard_control_sensors_enabled),
                       sensors_health=int(msg.onboard_control_sensors_health), sys_status_wall=now)
    return s
