"""What the emulated vehicle streams, how often, and how each message is filled as PX4 fills it.

Rates are in vehicle time (so at ``--speed S`` a host following time_boot_ms
sees the same stream, only sooner). Defaults: the API link gets
LOCAL_POSITION_NED, ATTITUDE and ATTITUDE_QUATERNION at 50 Hz (PX4's onboard
link streams them at 30-50 Hz), the GCS link at 10 Hz; both get HEARTBEAT,
SYS_STATUS, EXTENDED_SYS_STATE, SYSTEM_TIME and GPS_RAW_INT at 1 Hz,
GLOBAL_POSITION_INT at 10 Hz and HOME_POSITION at 0.5 Hz (the global ones
from the lab geo-origin, ``firmware_model.px4.geo``), and ORBIT_EXECUTION_STATUS at 2 Hz while orbiting.
MAV_CMD_SET_MESSAGE_INTERVAL changes a link's rate of any of them
(fastest 200 Hz: the commander tick).

While the position estimate is invalid (no mocap, an injected dropout)
LOCAL_POSITION_NED is not sent and SYS_STATUS reports vision position
unhealthy, so a host cannot mistake a frozen estimate for a live one.
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4 import orbit  # noqa: E402
from firmware_model.px4.commander import (  # noqa: E402
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
)
from firmware_model.px4.geo import PX4_SITL_HOME, GeoOrigin, global_position  # noqa: E402
from firmware_model.wire import frames  # noqa: E402
from firmware_model.wire.px4 import Px4Mode  # noqa: E402

M = mavlink2
MIN_INTERVAL_S = 0.005  # s, the commander tick: streams are evaluated no more often

STREAMED = (
    M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    M.MAVLINK_MSG_ID_HOME_POSITION, M.MAVLINK_MSG_ID_SYSTEM_TIME,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_GPS_RAW_INT,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,  # not streamed by default; on request or SET_MESSAGE_INTERVAL
    M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS,  # only while orbiting
)
_SLOW = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
         M.MAVLINK_MSG_ID_HOME_POSITION: 2.0, M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
         M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS: 0.5}  # 2 Hz as PX4 (mavlink_main.cpp)
_FAST = (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)
# GLOBAL_POSITION_INT at 10 Hz on both links (PX4's onboard mode streams 50 Hz): a lab host flies on the local
# position; the global one is for MAVSDK's and QGroundControl's maps, and a sped-up emulator multiplies every rate
_GLOBAL_S = {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1}
API_INTERVALS = {**_SLOW, **{m: 0.02 for m in _FAST}, **_GLOBAL_S}  # s
GCS_INTERVALS = {**_SLOW, **{m: 0.1 for m in _FAST}, **_GLOBAL_S}  # s

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR): what a Crazyflie 2.x has (BMI088 IMU, BMP388 baro, no mag)
_SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | M.MAV_SYS_STATUS_AHRS)
VISION = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION  # 128
# The global position is the lab estimate placed at the geo-origin; SYS_STATUS reports it as GPS, the bit MAVSDK's
# health.is_global_position_ok reads (telemetry_impl.cpp: present and healthy), as PX4 SITL's simulated GPS.
GPS = M.MAV_SYS_STATUS_SENSOR_GPS  # 32
GPS_SATELLITES = 10  # what PX4 SITL's simulated GPS reports
PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
# The vehicle's own geofence (the lab's box, GF_ACTION): present always, enabled unless GF_ACTION is 0, healthy
# while inside. Ground stations read a geofence that is not healthy as a breach (MAVProxy's fence module says
# "fence breach" when the health bit is clear, present or not), so the bit has to be there.
GEOFENCE = M.MAV_SYS_STATUS_GEOFENCE
# SYS_HAS_MAG (core.py): PX4 reports a compass present, enabled and healthy; MAVSDK's
# health.is_magnetometer_calibration_ok stays False while the bit is not present (telemetry_impl.cpp), and
# MAVSDK's mission example waits for it
MAG = M.MAV_SYS_STATUS_SENSOR_3D_MAG  # 4

# PX4 v1.15.0 release (major<<24 | minor<<16 | patch<<8 | FIRMWARE_VERSION_TYPE_OFFICIAL): the PX4 behaviour emulated
FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 255
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


def base_mode(mode: Px4Mode, armed: bool) -> int:
    """Return HEARTBEAT.base_mode as PX4 fills it (mavlink_messages.cpp get_mavlink_navigation_mode)."""
    flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if mode is Px4Mode.POSCTL:
        flags |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    else:
        flags |= M.MAV_MODE_FLAG_AUTO_ENABLED  # AUTO.* and OFFBOARD
    return flags


class StreamSchedule:
    """Per-link message intervals and due times (vehicle time)."""

    def __init__(self, defaults: dict[int, float]) -> None:
        self._defaults = dict(defaults)
        self.interval = dict(defaults)  # msgid -> s; absent = off
        self._due = {m: 0.0 for m in self.interval}

    def due(self, t: float) -> list[int]:
        """Return the message ids due at vehicle time ``t`` and schedule their next send."""
        out = []
        for msgid, nxt in self._due.items():
            if t + 1e-9 >= nxt:
                out.append(msgid)
                step = self.interval[msgid]
                nxt += step
                self._due[msgid] = nxt if nxt > t else t + step  # after a stall, no burst
        return out

    def set_interval(self, msgid: int, interval_us: float, t: float) -> int:
        """Apply MAV_CMD_SET_MESSAGE_INTERVAL (us; -1 off, 0 default); return the MAV_RESULT."""
        if msgid not in STREAMED:
            return MAV_RESULT_UNSUPPORTED
        if not math.isfinite(interval_us):
            return MAV_RESULT_DENIED
        if interval_us < 0:
            if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
                return MAV_RESULT_DENIED  # clients would drop us
            self.interval.pop(msgid, None)
            self._due.pop(msgid, None)
            return MAV_RESULT_ACCEPTED
        if interval_us == 0:
            if msgid not in self._defaults:
                self.interval.pop(msgid, None)
                self._due.pop(msgid, None)
                return MAV_RESULT_ACCEPTED
            self.interval[msgid] = self._defaults[msgid]
        else:
            self.interval[msgid] = max(MIN_INTERVAL_S, interval_us * 1e-6)
        self._due[msgid] = t
        return MAV_RESULT_ACCEPTED

    def interval_us(self, msgid: int) -> int:
        """Return MESSAGE_INTERVAL.interval_us of ``msgid`` (-1 off, 0 unsupported)."""
        if msgid not in STREAMED:
            return 0
        return int(round(self.interval[msgid] * 1e6)) if msgid in self.interval else -1


class Snapshot:
    """The state a batch of messages is filled from, in MAVLink's frames (built once per tick when needed)."""

    __slots__ = ("t", "ms", "pos", "vel", "q", "rpy", "rates", "valid", "armed", "mode", "landed_state", "home", "load",
                 "battery_mv", "geo", "fence_enabled", "fence_ok", "magnetometer", "orbit")

    def __init__(self, t: float, est: Any, valid: bool, armed: bool, mode: Px4Mode, landed_state: int,
                 home: tuple[float, float, float], load: float, geo: GeoOrigin = PX4_SITL_HOME) -> None:
        self.t = t
        self.ms = int(t * 1000.0) & 0xFFFFFFFF
        self.pos = frames.zup_to_ned(*est.pos)
        self.vel = frames.zup_to_ned(*est.vel)
        self.q = frames.quat_zup_to_ned(*est.quat)
        self.rpy = frames.euler_zyx(*self.q)
        self.rates = frames.body_rates_flu_to_frd(*est.omega)
        self.valid = valid
        self.armed = armed
        self.mode = mode
        self.landed_state = landed_state
        self.home = frames.zup_to_ned(*home)
        self.load = load
        self.geo = geo  # where the lab's origin is on Earth
        self.battery_mv = 0xFFFF  # SYS_STATUS.voltage_battery, UINT16_MAX "not sent"; the core sets the stack's
        self.fence_enabled = False  # the vehicle's geofence acts (GF_ACTION not 0)
        self.fence_ok = True  # the vehicle is inside it
        self.magnetometer = False  # SYS_HAS_MAG: a compass present, enabled and healthy in SYS_STATUS
        self.orbit: Any = None  # orbit.OrbitStatus while in ORBIT (ORBIT_EXECUTION_STATUS), else None


def send(mav: mavlink2.MAVLink, msgid: int, s: Snapshot) -> None:
    """Send message ``msgid`` filled from ``s`` on ``mav`` (nothing if it has no meaning now)."""
    if msgid == M.MAVLINK_MSG_ID_HEARTBEAT:
        status = M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY
        mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base_mode(s.mode, s.armed), s.mode.custom_mode,
                           status)
    elif msgid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
        if s.valid:
            mav.local_position_ned_send(s.ms, *s.pos, *s.vel)
    elif msgid == M.MAVLINK_MSG_ID_ATTITUDE:
        mav.attitude_send(s.ms, *s.rpy, *s.rates)
    elif msgid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
        mav.attitude_quaternion_send(s.ms, *s.q, *s.rates, (0.0, 0.0, 0.0, 0.0))
    elif msgid == M.MAVLINK_MSG_ID_SYS_STATUS:
        ok = VISION | PREARM | GPS if s.valid else 0
        mag = MAG if s.magnetometer else 0
        present = _SENSORS | VISION | PREARM | GPS | GEOFENCE | mag
        enabled = present if s.fence_enabled else present & ~GEOFENCE
        fence = GEOFENCE if s.fence_enabled and s.fence_ok else 0
        mav.sys_status_send(present, enabled, _SENSORS | ok | fence | mag, int(min(1000.0, s.load * 1000.0)),
                            s.battery_mv, -1, -1, 0, 0, 0, 0, 0, 0)
    elif msgid == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
        mav.extended_sys_state_send(M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)
    elif msgid in _GLOBAL:
        _GLOBAL[msgid](mav, s)
    elif msgid == M.MAVLINK_MSG_ID_SYSTEM_TIME:
        mav.system_time_send(int(time.time() * 1e6), s.ms)
    elif msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        send_autopilot_version(mav)
    elif msgid == M.MAVLINK_MSG_ID_ORBIT_EXECUTION_STATUS:
        if s.orbit is not None:
            orbit.execution_status(mav, s.t, s.orbit, s.geo)


def _global_position_int(mav: mavlink2.MAVLink, s: Snapshot) -> None:
    if not s.valid:
        return  # no estimate, no global position (as LOCAL_POSITION_NED)
    lat, lon, alt = global_position(s.geo, *s.pos)
    rel_mm = round((s.home[2] - s.pos[2]) * 1000.0)  # above home
    hdg = round((math.degrees(s.rpy[2]) % 360.0) * 100.0) % 36000
    vx, vy, vz = (round(v * 100.0) for v in s.vel)
    mav.global_position_int_send(s.ms, lat, lon, alt, rel_mm, vx, vy, vz, hdg)


def _gps_raw_int(mav: mavlink2.MAVLink, s: Snapshot) -> None:
    lat, lon, alt = global_position(s.geo, *s.pos)
    fix = M.GPS_FIX_TYPE_3D_FIX if s.valid else M.GPS_FIX_TYPE_NO_FIX
    speed = round(math.hypot(s.vel[0], s.vel[1]) * 100.0)
    cog = round((math.degrees(math.atan2(s.vel[1], s.vel[0])) % 360.0) * 100.0) % 36000
    mav.gps_raw_int_send(int(s.t * 1e6), fix, lat, lon, alt, 100, 100, speed, cog,
                         GPS_SATELLITES if s.valid else 0)


def _home_position(mav: mavlink2.MAVLink, s: Snapshot) -> None:
    # home is where the vehicle booted, on the lab floor; its AMSL altitude is the geo-origin's plus its height
    # (the commander reads NAV_TAKEOFF's AMSL param7 against the same origin)
    lat, lon, alt = global_position(s.geo, *s.home)
    mav.home_position_send(lat, lon, alt, *s.home, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, int(s.t * 1e6))


def _gps_global_origin(mav: mavlink2.MAVLink, s: Snapshot) -> None:
    lat, lon, alt = global_position(s.geo, 0.0, 0.0, 0.0)
    mav.gps_global_origin_send(lat, lon, alt, int(s.t * 1e6))


_GLOBAL = {M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _global_position_int, M.MAVLINK_MSG_ID_GPS_RAW_INT: _gps_raw_int,
           M.MAVLINK_MSG_ID_HOME_POSITION: _home_position, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: _gps_global_origin}


def send_autopilot_version(mav: mavlink2.MAVLink) -> None:
    """Send AUTOPILOT_VERSION with PX4's capability bits and a per-instance uid."""
    sysid = mav.srcSystem
    # flight_custom_version is PX4's git hash (8 bytes, MAVSDK shows its first 3 as the vendor version): none here
    mav.autopilot_version_send(CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, b"\0" * 8, b"\0" * 8, b"\0" * 8,
                               0x1209, 0x4B46, 0x4B46_0000 + sysid, bytes([sysid]) + b"\0" * 17)
