"""The emulated vehicle's place on Earth: a lab geo-origin and PX4's local <-> global projection.

A lab has no GPS, but MAVSDK's examples (and QGroundControl's map) wait for
a global position and a home: PX4 SITL gives both from its simulated GPS at
a default home. The emulator does the same from a lab geo-origin (the
profile's ``[geo] origin``, PX4 SITL's default home when absent): the lab
frame's origin (z = 0, the floor) is at that latitude, longitude and
altitude AMSL, and a local NED position maps to latitude/longitude with
PX4's azimuthal equidistant projection (PX4-Autopilot
src/lib/geo/geo.cpp, ``MapProjection::reproject``), so a host converting
back with PX4's own code gets the local position again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0  # CONSTANTS_RADIUS_OF_EARTH (PX4 src/lib/geo/geo.h)


@dataclass(frozen=True)
class GeoOrigin:
    """Where the lab frame's origin is on Earth."""

    lat_deg: float  # deg, WGS84 latitude
    lon_deg: float  # deg, WGS84 longitude
    alt_m: float  # m AMSL of the lab floor (z = 0)


# PX4 SITL's default home (PX4_HOME_LAT/LON/ALT in ROMFS/px4fmu_common/init.d-posix/px4-rc.simulator): Zurich
PX4_SITL_HOME = GeoOrigin(47.397742, 8.545594, 488.0)


def reproject(origin: GeoOrigin, north_m: float, east_m: float) -> tuple[float, float]:
    """Return (lat, lon) in degrees of the local point ``north_m``, ``east_m`` from ``origin``."""
    lat0 = math.radians(origin.lat_deg)
    lon0 = math.radians(origin.lon_deg)
    x = north_m / EARTH_RADIUS_M
    y = east_m / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c == 0.0:
        return origin.lat_deg, origin.lon_deg
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + (x * sin_c * math.cos(lat0)) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon)


def project(origin: GeoOrigin, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Return (north, east) in m of (lat, lon) from ``origin`` (PX4 ``MapProjection::project``)."""
    lat0, lon0 = math.radians(origin.lat_deg), math.radians(origin.lon_deg)
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    cos_d_lon = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * cos_d_lon))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 0.0 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * cos_d_lon) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(lon - lon0) * EARTH_RADIUS_M
    return north, east


def global_position(origin: GeoOrigin, north_m: float, east_m: float, down_m: float) -> tuple[int, int, int]:
    """Return GLOBAL_POSITION_INT's (lat degE7, lon degE7, alt mm AMSL) of a local NED point."""
    lat, lon = reproject(origin, north_m, east_m)
    return round(lat * 1e7), round(lon * 1e7), round((origin.alt_m - down_m) * 1000.0)
