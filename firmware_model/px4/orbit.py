"""MAV_CMD_DO_ORBIT (MAVSDK's ``action.do_orbit``): circle a centre at a radius and speed, as PX4's Orbit mode does.

PX4 (src/modules/flight_mode_manager/tasks/Orbit/FlightTaskOrbit.cpp, Commander.cpp ``VEHICLE_CMD_DO_ORBIT``):

- the command switches to NAVIGATION_STATE_ORBIT (custom mode POSCTL/ORBIT);
- param1 radius (m): its sign is the direction, positive clockwise seen from
  above; the magnitude is clamped to [radius minimum, MC_ORBIT_RAD_MAX];
  NaN: the minimum; param2 tangential speed (m/s, NaN: 1 m/s), refused when
  not below MPC_XY_VEL_MAX or when v^2 / r is not below the horizontal
  acceleration limit (here MPC_ACC_HOR); param3 yaw behaviour
  (ORBIT_YAW_BEHAVIOUR: 0 front to the centre, 1 initial heading,
  2 uncontrolled, 3 front tangent, 4 RC); x/y the centre's latitude and
  longitude (NaN: one radius south of the vehicle, which is then on the
  circle's north point, as FlightTaskOrbit::activate), z the altitude (AMSL;
  NaN keeps the altitude);
- the vehicle first flies perpendicular onto the circle at MPC_XY_CRUISE,
  then circles with the tangential velocity and the centripetal acceleration
  as feedforward;
- ORBIT_EXECUTION_STATUS (2 Hz, mavlink_main.cpp) reports the signed radius,
  frame MAV_FRAME_GLOBAL (0), the centre's lat/lon (degE7) and altitude AMSL.

Beyond PX4: the whole circle (and the straight way onto it) is checked against
the vehicle's fence before the orbit starts; an orbit that would leave it is
DENIED with a STATUSTEXT and the vehicle keeps doing what it did. PX4 only
finds out at the breach. The setpoint goes round at most LEASH_M ahead of
the vehicle (PX4 steers from the vehicle's own position too): a vehicle that
cannot fly the asked speed circles at its own, on the circle. The minimum radius is ORBIT_RADIUS_MIN_M, not PX4's
1 m: a lab room is a few metres across.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_model.px4.commander import (
    LAND_SPEED_MPS,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    TAKEOFF_SPEED_MPS,
    Estimate,
    Target,
)
from firmware_model.px4.geo import GeoOrigin, global_position
from firmware_model.px4.params import MAV_PARAM_TYPE_REAL32, Param
from firmware_model.px4.reposition import LEASH_M, Navigated, RepositionRequest, StraightLine, lab_target
from firmware_model.wire.frames import Vec3, zup_to_ned
from firmware_model.wire.px4 import Px4Mode

ORBIT_RADIUS_MIN_M = 0.2  # m; PX4 FlightTaskOrbit's _radius_min is 1 m, too wide for a room
DEFAULT_SPEED_MPS = 1.0  # m/s, PX4 FlightTaskOrbit::activate's _v
RAMP_S = 1.0  # s to reach the orbit speed once on the circle (PX4 limits the acceleration along the circle too)
FENCE_SAMPLES = 360  # points checked around the circle (every degree, the four axis-aligned extremes included)
YAW_FRONT_TO_CENTER, YAW_INITIAL, YAW_UNCONTROLLED, YAW_TANGENT, YAW_RC = 0, 1, 2, 3, 4  # ORBIT_YAW_BEHAVIOUR
MAV_FRAME_GLOBAL = 0

real = MAV_PARAM_TYPE_REAL32
PARAMS = [  # PX4 names, units and ranges (multicopter position control / flight task parameters)
    Param("MC_ORBIT_RAD_MAX", real, 1000.0, min=1.0, max=10000.0, unit="m", description="Maximum orbit radius"),
    Param("MPC_XY_VEL_MAX", real, 12.0, min=0.0, max=20.0, unit="m/s",
          description="Maximum horizontal velocity (an orbit's speed limit; the Crazyflie's pid flies <= 1.1)"),
    Param("MPC_ACC_HOR", real, 3.0, min=0.5, max=15.0, unit="m/s^2",
          description="Horizontal acceleration limit (PX4 3.0)"),
]


@dataclass(frozen=True)
class OrbitStatus:
    """What ORBIT_EXECUTION_STATUS carries: the signed radius and the centre."""

    radius_m: float  # m, > 0 clockwise seen from above (PX4's sign)
    centre: Vec3  # m, lab frame (the orbit's height in z)


class Orbit:
    """The orbit flight task: onto the circle, then around it; ``target`` once per commander tick."""

    lifts_off = False  # a FlightTask that never lifts the vehicle off the floor

    def __init__(self, centre: Vec3, radius_m: float, speed_mps: float, yaw_behaviour: int, est: Estimate,
                 approach_speed: float) -> None:
        self.centre = centre
        self.radius = abs(radius_m)
        self.clockwise = radius_m > 0
        self.speed = speed_mps
        self.yaw_behaviour = yaw_behaviour
        self._yaw0 = est.yaw
        start = self.closest_point(est.pos)
        self._angle = math.atan2(start[1] - centre[1], start[0] - centre[0])
        self._approach: StraightLine | None = StraightLine(est.pos, start, approach_speed, TAKEOFF_SPEED_MPS,
                                                           LAND_SPEED_MPS)
        self._t_on_circle = 0.0

    def closest_point(self, p: Vec3) -> Vec3:
        """Return the circle's point nearest ``p`` (straight north of the centre when ``p`` is on it)."""
        cx, cy, cz = self.centre
        dx, dy = p[0] - cx, p[1] - cy
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 1e-6 else (0.0, 1.0)
        return (cx + ux * self.radius, cy + uy * self.radius, cz)

    def points(self) -> list[Vec3]:
        """Return FENCE_SAMPLES points on the circle (m, lab frame)."""
        cx, cy, cz = self.centre
        return [(cx + self.radius * math.cos(a), cy + self.radius * math.sin(a), cz)
                for a in (2.0 * math.pi * k / FENCE_SAMPLES for k in range(FENCE_SAMPLES))]

    def status(self) -> OrbitStatus:
        """Return the orbit as ORBIT_EXECUTION_STATUS reports it."""
        return OrbitStatus(self.radius if self.clockwise else -self.radius, self.centre)

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return this tick's setpoint (``dt`` s since the last; a FlightTask, never called landed)."""
        if self._approach is not None:
            pos, vel = self._approach.step(dt, est.pos)
            if self._approach.remaining > 0.0:
                return Target(pos=pos, vel=vel, yaw=self._yaw(pos, est))
            self._approach = None
        self._t_on_circle += dt
        v = self.speed * min(1.0, self._t_on_circle / RAMP_S)
        omega = (-v if self.clockwise else v) / self.radius  # rad/s about z up: clockwise from above is negative
        cx, cy, cz = self.centre
        self._angle += omega * dt
        # never more than LEASH_M ahead of the vehicle along the circle: a vehicle slower than the asked speed
        # goes round at its own, on the circle, instead of cutting across after a runaway setpoint
        here = math.atan2(est.pos[1] - cy, est.pos[0] - cx)
        ahead = math.remainder(self._angle - here, 2.0 * math.pi) * math.copysign(1.0, omega)
        max_ahead = LEASH_M / self.radius
        if ahead > max_ahead:
            self._angle = here + math.copysign(max_ahead, omega)
        c, s = math.cos(self._angle), math.sin(self._angle)
        r = self.radius
        pos = (cx + r * c, cy + r * s, cz)
        vel = (-r * omega * s, r * omega * c, 0.0)
        acc = (-r * omega * omega * c, -r * omega * omega * s, 0.0)
        return Target(pos=pos, vel=vel, acc=acc, yaw=self._yaw(pos, est))

    def _yaw(self, pos: Vec3, est: Estimate) -> float:
        """Return the heading (rad, z up) the yaw behaviour asks for at ``pos``."""
        b = self.yaw_behaviour
        if b == YAW_INITIAL:
            return self._yaw0
        if b in (YAW_UNCONTROLLED, YAW_RC):
            return est.yaw
        to_centre = math.atan2(self.centre[1] - pos[1], self.centre[0] - pos[0])
        if b == YAW_TANGENT:
            return to_centre + (math.pi / 2.0 if self.clockwise else -math.pi / 2.0)
        return to_centre


def execute(core: Navigated, params: tuple, frame: int | None) -> int:
    """Answer DO_ORBIT (params: param1..param7; ``frame`` None for COMMAND_LONG); return the MAV_RESULT."""
    cmd = core.commander
    est = cmd.estimate
    if not est.valid:
        cmd.messages.append((4, "Orbit denied: no local position estimate"))
        return MAV_RESULT_TEMPORARILY_REJECTED
    if not cmd.armed or cmd.landed:
        cmd.messages.append((4, "Orbit denied: not in air"))
        return MAV_RESULT_DENIED
    orbit_or_why = plan(core, params, frame, est)
    if isinstance(orbit_or_why, str):
        cmd.messages.append((4, f"Orbit denied: {orbit_or_why}"))
        return MAV_RESULT_DENIED
    cmd.fly(Px4Mode.ORBIT, orbit_or_why)
    return MAV_RESULT_ACCEPTED


def plan(core: Navigated, params: tuple, frame: int | None, est: Estimate) -> Orbit | str:
    """Return the orbit DO_ORBIT's ``params`` ask for, or why it is refused (PX4's limits, then the fence)."""
    param = core.params.get
    radius = params[0] if math.isfinite(params[0]) and params[0] != 0.0 else ORBIT_RADIUS_MIN_M
    radius = math.copysign(min(max(abs(radius), ORBIT_RADIUS_MIN_M), param("MC_ORBIT_RAD_MAX")), radius)
    speed = abs(params[1]) if math.isfinite(params[1]) else DEFAULT_SPEED_MPS
    if speed >= param("MPC_XY_VEL_MAX"):
        return f"speed {speed:g} m/s not below MPC_XY_VEL_MAX {param('MPC_XY_VEL_MAX'):g} m/s"
    if speed * speed >= param("MPC_ACC_HOR") * abs(radius):
        return f"{speed:g} m/s on {abs(radius):g} m needs {speed * speed / abs(radius):.2f} m/s^2 > MPC_ACC_HOR"
    yaw = int(params[2]) if math.isfinite(params[2]) and 0 <= params[2] <= YAW_RC else YAW_FRONT_TO_CENTER
    x, y, z = params[4], params[5], params[6]
    scale = 1e-7 if frame is not None else 1.0
    on_circle = not (math.isfinite(x) and math.isfinite(y))
    req = RepositionRequest(None if on_circle else x * scale, None if on_circle else y * scale,
                            z if math.isfinite(z) else None, False, None)
    centre = lab_target(req, core.geo, core.home, est.pos)
    if on_circle:
        centre = (centre[0], centre[1] - abs(radius), centre[2])  # the vehicle on the circle's north point
    orbit = Orbit(centre, radius, speed, yaw, est, param("MPC_XY_CRUISE"))
    for p in [est.pos, orbit.closest_point(est.pos), *orbit.points()]:  # convex fence: the way on is inside too
        why = core.fence.breach(p)
        if why is not None:
            return f"geofence: {why}"
    return orbit


def execution_status(mav, t: float, status: OrbitStatus, geo: GeoOrigin) -> None:
    """Send ORBIT_EXECUTION_STATUS for ``status`` at vehicle time ``t`` (s) on ``mav``."""
    lat, lon, alt_mm = global_position(geo, *zup_to_ned(*status.centre))
    mav.orbit_execution_status_send(int(t * 1e6), status.radius_m, MAV_FRAME_GLOBAL, lat, lon, alt_mm / 1000.0)
