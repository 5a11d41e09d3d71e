"""MAV_CMD_DO_REPOSITION (MAVSDK's ``action.goto_location``): fly to a global position and hold there, as PX4 does.

PX4 splits the command in two (PX4-Autopilot src/modules/commander/Commander.cpp,
``VEHICLE_CMD_DO_REPOSITION``; src/modules/navigator/navigator_main.cpp):

- the commander only switches the mode: param2 must be exactly
  MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (1), else the answer is UNSUPPORTED;
  then it enters AUTO.LOITER (Hold): ACCEPTED, or TEMPORARILY_REJECTED when
  Hold is not available (no local position);
- the navigator, armed, takes the target: param4 yaw (rad; NaN keeps the
  heading), param5/param6 latitude/longitude (NaN: stay where it is
  horizontally), param7 altitude (NaN: keep the altitude). A target outside
  the geofence is ignored with a critical "Reposition is outside geofence"
  STATUSTEXT: the command stays ACCEPTED (the commander answered it) and the
  vehicle holds where it is. Nothing moves it outside its fence.

The altitude is AMSL for COMMAND_LONG and the GLOBAL frames, above home for
the GLOBAL_RELATIVE_ALT frames (MAVLink MAV_FRAME). Latitude/longitude go to
the lab frame through PX4's projection around the lab's geo-origin
(``firmware_model.px4.geo``, the one owner).

The way there is a straight line (inside a convex fence when both ends are)
flown at MPC_XY_CRUISE horizontally and the takeoff/land speeds vertically,
slowing in the last part of the way as PX4's jerk-limited auto trajectory
does (FlightTaskAuto), and waiting while it leads the vehicle by more than
LEASH_M, so a setpoint never runs away from a small vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

from firmware_model.px4.commander import (
    LAND_SPEED_MPS,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    TAKEOFF_SPEED_MPS,
    VEL_CARROT_MAX_M,
    Commander,
    Estimate,
    Target,
)
from firmware_model.px4.geo import GeoOrigin, project
from firmware_model.px4.geofence import VehicleFence
from firmware_model.px4.params import MAV_PARAM_TYPE_REAL32, Param, ParamTable
from firmware_model.wire.frames import Vec3, ned_to_zup, yaw_ned_to_zup
from firmware_model.wire.px4 import Px4Mode

MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1  # MAV_DO_REPOSITION_FLAGS (common.xml)
# MAV_FRAME values whose altitude is above home (common.xml); the others (GLOBAL 0, GLOBAL_INT 5) are AMSL
RELATIVE_ALT_FRAMES = (3, 6)  # MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
EASE_PER_S = 1.5  # 1/s: the last part of the way slows as exp(-1.5 t), as the takeoff climb (commander.py)
OUTSIDE_FENCE = "Reposition is outside geofence"  # PX4 navigator_main.cpp's text, sent as MAV_SEVERITY_CRITICAL
MAV_SEVERITY_CRITICAL = 2
LEASH_M = VEL_CARROT_MAX_M  # m a moving setpoint may lead the vehicle: the commander's velocity-carrot leash

real = MAV_PARAM_TYPE_REAL32
PARAMS = [  # read by MAVSDK's action plugin (action_impl.hpp: MIS_TAKEOFF_ALT, MPC_XY_CRUISE, RTL_RETURN_ALT)
    Param("MPC_XY_CRUISE", real, 5.0, min=0.1, max=20.0, unit="m/s",
          description="Horizontal speed in auto modes, goto and the way onto an orbit (PX4 5; the setpoint waits "
                      "for a slower vehicle)"),
    Param("RTL_RETURN_ALT", real, 1.0, min=0.0, max=150.0, unit="m",
          description="Return altitude above home (PX4 60): AUTO.RTL climbs to it, below the fence's ceiling"),
]


class Navigated(Protocol):
    """What a guided command needs of the vehicle core (``firmware_model.px4.core.VehicleCore``)."""

    commander: Commander
    params: ParamTable
    fence: VehicleFence
    home: Vec3  # m, lab frame

    @property
    def t(self) -> float: ...  # s, vehicle time
    @property
    def geo(self) -> GeoOrigin: ...  # the lab's place on Earth


@dataclass(frozen=True)
class RepositionRequest:
    """DO_REPOSITION's parameters as the navigator reads them; None = keep the current value."""

    lat_deg: float | None
    lon_deg: float | None
    alt_m: float | None  # m, AMSL, or above home when ``relative_alt``
    relative_alt: bool
    yaw: float | None  # rad, NED heading (MAVLink's)


def parse(params: tuple, frame: int | None) -> RepositionRequest:
    """Return the request in COMMAND_LONG/COMMAND_INT ``params`` (param1..param7; ``frame`` None for COMMAND_LONG,
    whose x/y are degrees, while COMMAND_INT's are degE7 integers)."""
    x, y, z = params[4], params[5], params[6]
    scale = 1e-7 if frame is not None else 1.0
    lat = x * scale if math.isfinite(x) else None
    lon = y * scale if math.isfinite(y) else None
    if lat is None or lon is None:
        lat = lon = None
    return RepositionRequest(lat, lon, z if math.isfinite(z) else None, frame in RELATIVE_ALT_FRAMES,
                             params[3] if math.isfinite(params[3]) else None)


def mode_change_supported(param2: float) -> bool:
    """Return True when param2 asks for the mode change, the only way PX4's commander takes the command."""
    return math.isfinite(param2) and int(param2) == MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


def lab_target(req: RepositionRequest, geo: GeoOrigin, home: Vec3, current: Vec3) -> Vec3:
    """Return the request's target in the lab frame (m, z up); fields it leaves out keep ``current``'s."""
    if req.lat_deg is None or req.lon_deg is None:
        x, y = current[0], current[1]
    else:
        north, east = project(geo, req.lat_deg, req.lon_deg)
        x, y, _ = ned_to_zup(north, east, 0.0)
    if req.alt_m is None:
        z = current[2]
    else:
        z = home[2] + req.alt_m if req.relative_alt else req.alt_m - geo.alt_m
    return (x, y, z)


class StraightLine:
    """A setpoint that travels from ``start`` to ``goal`` (m, lab frame) and then stays on the goal.

    Speeds in m/s: ``xy_speed`` horizontally, ``up_speed``/``down_speed`` vertically; the vertical and
    horizontal parts arrive together (the slower sets the pace).
    """

    def __init__(self, start: Vec3, goal: Vec3, xy_speed: float, up_speed: float, down_speed: float) -> None:
        self.goal = goal
        self._pos = start
        d = math.dist(start, goal)
        self._dir: Vec3 = tuple((g - s) / d for g, s in zip(goal, start, strict=True)) if d > 0 else (0.0, 0.0, 0.0)  # type: ignore[assignment]
        # the fastest speed along the line that keeps both components within their limits
        hor = math.hypot(self._dir[0], self._dir[1])
        vz = self._dir[2]
        limits = [xy_speed / hor if hor > 1e-9 else math.inf,
                  (up_speed if vz > 0 else down_speed) / abs(vz) if abs(vz) > 1e-9 else math.inf]
        self.speed = min(limits) if d > 0 else 0.0

    @property
    def remaining(self) -> float:
        """Return the distance (m) the setpoint has still to travel."""
        return math.dist(self._pos, self.goal)

    def step(self, dt: float, vehicle: Vec3 | None = None) -> tuple[Vec3, Vec3]:
        """Advance ``dt`` s; return the setpoint's (position m, velocity m/s). With the ``vehicle``'s position the
        setpoint waits while it leads it by more than LEASH_M (a speed the vehicle cannot fly)."""
        left = self.remaining
        speed = min(self.speed, EASE_PER_S * left)
        if vehicle is not None and math.dist(self._pos, vehicle) > LEASH_M:
            speed = 0.0
        if left < 1e-3 or (speed > 0.0 and speed * dt >= left):
            self._pos = self.goal
            return self.goal, (0.0, 0.0, 0.0)
        self._pos = tuple(p + u * speed * dt for p, u in zip(self._pos, self._dir, strict=True))  # type: ignore[assignment]
        vel: Vec3 = (self._dir[0] * speed, self._dir[1] * speed, self._dir[2] * speed)
        return self._pos, vel


class Reposition:
    """The Hold-mode task flying a reposition: the straight line to the goal, then the goal."""

    lifts_off = False  # a FlightTask that never lifts the vehicle off the floor

    def __init__(self, line: StraightLine, yaw: float) -> None:
        self.line = line
        self.yaw = yaw  # rad, z up

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return this tick's setpoint (``dt`` s since the last; a FlightTask, never called landed)."""
        pos, vel = self.line.step(dt, est.pos)
        return Target(pos=pos, vel=vel, yaw=self.yaw)


def execute(core: Navigated, params: tuple, frame: int | None) -> int:
    """Answer DO_REPOSITION (params: param1..param7; ``frame`` None for COMMAND_LONG); return the MAV_RESULT."""
    cmd = core.commander
    if not mode_change_supported(params[1]):
        return MAV_RESULT_UNSUPPORTED  # PX4's commander: only "change mode" is supported
    est = cmd.estimate
    if not est.valid:
        cmd.messages.append((4, "Switching to HOLD denied: no local position estimate"))
        return MAV_RESULT_TEMPORARILY_REJECTED
    req = parse(params, frame)
    if not cmd.armed or cmd.landed:
        cmd.set_mode(Px4Mode.HOLD, core.t)  # the navigator takes a target only in the air (and armed)
        return MAV_RESULT_ACCEPTED
    goal = lab_target(req, core.geo, core.home, est.pos)
    why = core.fence.breach(goal)
    if why is not None:
        cmd.set_mode(Px4Mode.HOLD, core.t)  # entered now: holds where it is; already in Hold: what it did
        cmd.messages.append((MAV_SEVERITY_CRITICAL, OUTSIDE_FENCE))
        cmd.messages.append((4, f"Reposition target: {why}"))
        return MAV_RESULT_ACCEPTED  # "CMD_DO_REPOSITION is acknowledged by commander" (navigator_main.cpp)
    yaw = est.yaw if req.yaw is None else yaw_ned_to_zup(req.yaw)
    line = StraightLine(est.pos, goal, core.params.get("MPC_XY_CRUISE"), TAKEOFF_SPEED_MPS, LAND_SPEED_MPS)
    cmd.fly(Px4Mode.HOLD, Reposition(line, yaw))
    return MAV_RESULT_ACCEPTED
