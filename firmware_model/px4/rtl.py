"""AUTO.RTL (MAV_CMD_NAV_RETURN_TO_LAUNCH, MAVSDK's ``action.return_to_launch``): fly home and land, as PX4 does.

PX4's navigator (src/modules/navigator/rtl_direct.cpp, a multicopter with its home set) flies Return in
phases, all in the mode AUTO.RTL: climb where it is to RTL_RETURN_ALT above home (or stay higher if it is
already), fly straight to above home at that altitude, descend and land there, then the commander's
COM_DISARM_LAND disarms. Here:

- the climb and the way home are two straight legs (``reposition.StraightLine``, MPC_XY_CRUISE and the
  takeoff/land speeds, the same leash on the vehicle), then the commander's own landing (as AUTO.LAND,
  the mode staying AUTO.RTL);
- the return altitude is kept below the fence's ceiling (by the fence margin the sticks use), and the two
  legs are checked against the fence before anything moves: a Return that would leave it is refused
  (TEMPORARILY_REJECTED, said). PX4 does not check; nothing here may move the vehicle outside its fence;
- on the ground Return is refused ("already landed"): PX4 would land at once, which is where it is.
"""

from __future__ import annotations

import math

from firmware_model.px4.commander import LAND_SPEED_MPS, TAKEOFF_SPEED_MPS, Commander, Estimate, Target
from firmware_model.px4.manual_control import FENCE_MARGIN_M
from firmware_model.px4.reposition import Navigated, StraightLine
from firmware_model.wire.frames import Vec3

OVER_HOME_M = 0.1  # m: the vehicle this close to above home (horizontally) starts its descent


class ReturnToLaunch:
    """The AUTO.RTL task: climb, fly home, then hand the descent to the commander's landing."""

    lifts_off = False  # a FlightTask that never lifts the vehicle off the floor

    def __init__(self, commander: Commander, legs: list[StraightLine], home: Vec3, yaw: float) -> None:
        self._commander = commander
        self._legs = legs
        self._home = home
        self.yaw = yaw  # rad, z up: Return keeps the heading it had

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return this tick's setpoint (``dt`` s since the last; a FlightTask, never called landed)."""
        leg = self._legs[0]
        pos, vel = leg.step(dt, est.pos)
        if leg.remaining < 1e-3 and len(self._legs) > 1:
            self._legs.pop(0)
        elif leg.remaining < 1e-3 and math.hypot(est.pos[0] - self._home[0], est.pos[1] - self._home[1]) < OVER_HOME_M:
            self._commander.descend_here()  # over home: land, still in AUTO.RTL
        return Target(pos=pos, vel=vel, yaw=self.yaw)


def start(core: Navigated, est: Estimate, now: float) -> ReturnToLaunch | str:
    """Return the Return task from where the vehicle is, or why Return cannot start (the commander's factory)."""
    cmd = core.commander
    if cmd.landed:
        return "Return denied: already landed"
    fence = core.fence
    home = core.home
    z = max(est.pos[2], home[2] + core.params.get("RTL_RETURN_ALT"))
    # below the ceiling by the sticks' margin, but never lower than it is: Return does not descend to go home
    z = max(min(z, fence.clamp((home[0], home[1], z), FENCE_MARGIN_M)[2]), est.pos[2])
    climb: Vec3 = (est.pos[0], est.pos[1], z)
    above_home: Vec3 = (home[0], home[1], z)
    for a, b in ((est.pos, climb), (climb, above_home)):
        why = fence.segment_breach(a, b)
        if why is not None:
            return f"Return denied: geofence: {why}"
    cruise = core.params.get("MPC_XY_CRUISE")
    legs = [StraightLine(est.pos, climb, cruise, TAKEOFF_SPEED_MPS, LAND_SPEED_MPS),
            StraightLine(climb, above_home, cruise, TAKEOFF_SPEED_MPS, LAND_SPEED_MPS)]
    return ReturnToLaunch(cmd, legs, home, est.yaw)
