"""AUTO.MISSION: the emulated vehicle flies an uploaded mission, as PX4's navigator flies one on a multicopter.

The protocol that brings the items aboard is ``firmware_model.px4.mission``;
this module turns the accepted items into lab-frame steps (``compile_steps``,
through ``firmware_model.px4.geo``, the one owner of geo conversion, and
``firmware_model.wire.frames``) and gives the commander its target every tick
while the mode is AUTO.MISSION (``MissionFlight``, the commander's
``FlightTask`` for that mode).

PX4 behaviour reproduced (navigator mission_base.cpp, mission_block.cpp,
MissionFeasibility/FeasibilityChecker.cpp):

- flown items: NAV_WAYPOINT (param1 hold time s, param2 acceptance radius m,
  param4 yaw deg), NAV_LOITER_UNLIM (never left), NAV_LOITER_TIME (param1 s),
  NAV_TAKEOFF (climb where the vehicle stands; reached on altitude alone),
  NAV_LAND (fly over the point, descend; reached when landed),
  NAV_RETURN_TO_LAUNCH, NAV_DELAY (param1 s), DO_CHANGE_SPEED (param2 m/s);
  payload commands (camera, gimbal, ROI) are accepted and done at once: the
  emulated vehicle carries no payload;
- a waypoint is reached when the estimate is within its acceptance radius
  horizontally (param2 when > 0, else NAV_ACC_RAD, PX4 default 10 m) and
  within NAV_MC_ALT_RAD (0.8 m) vertically; then its hold time runs;
- a mission started on the ground that does not begin with a takeoff climbs
  first (PX4's checkClimbRequired) to the first position's height;
- after the last item the vehicle holds where it is (mission finished,
  MISSION_STATE_COMPLETE); a finished mission started again begins at item 0;
- Hold pauses; AUTO.MISSION again resumes at the current item.

Deviation: PX4 switches to AUTO.RTL for a NAV_RETURN_TO_LAUNCH item; here the
mode stays AUTO.MISSION while the vehicle flies back over home at its height
and lands there (there is no separate RTL mode in the emulator).

Safety: every leg the mission would fly, from where the vehicle is, is
checked against the vehicle's fence (``VehicleFence.segment_breach``) when
the mission is uploaded and again when AUTO.MISSION is entered; a target
outside the fence is never handed to the controller (the leg stops at the
last point inside and GF_ACTION applies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from firmware_model.px4.commander import LAND_SPEED_MPS, OFFBOARD_TAKEOFF_M, Estimate, Target
from firmware_model.px4.geo import GeoOrigin, project
from firmware_model.wire import frames
from firmware_model.wire.frames import Vec3
from firmware_model.wire.px4 import Px4Mode

if TYPE_CHECKING:
    from firmware_model.px4.commander import Commander
    from firmware_model.px4.geofence import VehicleFence

# MAV_CMD numbers (MAVLink common.xml)
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF = 16, 17, 19, 20, 21, 22
NAV_DELAY, DO_CHANGE_SPEED = 93, 178
POSITION_COMMANDS = frozenset((NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF))
# accepted as PX4 accepts them, done at once: no camera, gimbal or mount on the emulated vehicle
PAYLOAD_COMMANDS = frozenset((189, 197, 203, 204, 205, 206, 214, 530, 531, 532, 1000, 1001, 2000, 2001, 2500, 2501))
MISSION_FRAME_COMMANDS = frozenset((NAV_RETURN_TO_LAUNCH, NAV_DELAY, DO_CHANGE_SPEED)) | PAYLOAD_COMMANDS
# MAV_FRAME: (altitude relative to home, lat/lon as degE7 integers)
GLOBAL_FRAMES = {0: (False, False), 3: (True, False), 5: (False, True), 6: (True, True)}
MISSION_FRAME = 2

NAV_ACC_RAD_M = 10.0  # m, PX4 NAV_ACC_RAD default (navigator_params.c)
NAV_MC_ALT_RAD_M = 0.8  # m, PX4 NAV_MC_ALT_RAD default (navigator_params.c)
CRUISE_MPS = 0.5  # m/s along a leg; PX4 MPC_XY_CRUISE is 5 m/s for 1-2 kg vehicles, a 27 g one in a room flies slower
SPEED_MAX_MPS = 1.0  # m/s: DO_CHANGE_SPEED is capped here (the pid cascade limits its velocity setpoint to 1.1 m/s)
LAND_OVER_M = 0.1  # m: a landing descends once the estimate is this close above the land point (or the item's radius)
FLOOR_PUSH_M = 0.5  # m below home a landing aims, so the controller presses down until touchdown (as the commander)


@dataclass(frozen=True)
class Step:
    """One mission item as the vehicle flies it (lab frame, z up)."""

    seq: int  # the item's index in the mission
    command: int  # MAV_CMD
    pos: Vec3 | None = None  # m; None for an item without a position
    hold_s: float = 0.0  # s to stay once reached (WAYPOINT, LOITER_TIME param1; DELAY param1)
    acceptance_m: float | None = None  # m; None: NAV_ACC_RAD
    yaw: float | None = None  # rad, z-up; None: keep the heading
    speed_mps: float | None = None  # DO_CHANGE_SPEED
    autocontinue: bool = True


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def compile_step(item, geo: GeoOrigin, home: Vec3) -> Step:
    """Return the ``Step`` of a stored mission item (``firmware_model.px4.mission.Item``): positions in the lab."""
    p1, p2, _, p4 = item.params
    pos = None
    if item.frame in GLOBAL_FRAMES and item.command in POSITION_COMMANDS:
        relative, _ = GLOBAL_FRAMES[item.frame]
        north, east = project(geo, item.x * 1e-7, item.y * 1e-7)  # stored as degE7 (as MISSION_ITEM_INT)
        z = home[2] + item.z if relative else item.z - geo.alt_m  # lab z = 0 is the geo-origin's altitude
        x, y, _ = frames.ned_to_zup(north, east, 0.0)
        pos = (x, y, z)
    yaw = None if _finite(p4) is None or item.command == NAV_LAND else frames.yaw_ned_to_zup(math.radians(p4))
    hold = p1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_DELAY) and math.isfinite(p1) else 0.0
    acc = p2 if item.command == NAV_WAYPOINT and math.isfinite(p2) and p2 > 0.0 else None
    speed = p2 if item.command == DO_CHANGE_SPEED and math.isfinite(p2) and p2 > 0.0 else None
    return Step(item.seq, item.command, pos, max(0.0, hold), acc, yaw, speed, bool(item.autocontinue))


def legs(start: Vec3, steps: list[Step], home: Vec3) -> list[tuple[int, Vec3, Vec3]]:
    """Return the straight legs (seq, from, to) the vehicle flies from ``start`` through ``steps`` (lab frame)."""
    out = []
    here = start
    for s in steps:
        if s.command == NAV_TAKEOFF and s.pos is not None:
            to: Vec3 = (here[0], here[1], max(here[2], s.pos[2]))
        elif s.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            xy = (s.pos[0], s.pos[1]) if s.pos is not None else (home[0], home[1])
            out.append((s.seq, here, (xy[0], xy[1], here[2])))
            to = (xy[0], xy[1], home[2])  # down to the floor: the fence bounds heights from above only
        elif s.pos is not None:
            to = s.pos
        else:
            continue
        out.append((s.seq, here, to))
        here = to
    return out


def path_breach(fence: "VehicleFence", start: Vec3, steps: list[Step], home: Vec3) -> str | None:
    """Return "item N: why" for the first leg of the mission that leaves the fence, or None."""
    for s in steps:
        if s.pos is not None:
            why = fence.breach(s.pos)
            if why is not None:
                return f"item {s.seq} is outside the geofence: {why}"
    for seq, a, b in legs(start, steps, home):
        why = fence.segment_breach(a, b)
        if why is not None:
            return f"the leg to item {seq} leaves the geofence: {why}"
    return None


class MissionFlight:
    """The commander's FlightTask for AUTO.MISSION; ``param`` reads NAV_ACC_RAD, NAV_MC_ALT_RAD, MIS_TAKEOFF_ALT."""

    def __init__(self, commander: "Commander", fence: "VehicleFence", param: Callable[[str], float]) -> None:
        self.commander = commander
        self.fence = fence
        self._param = param
        self.steps: list[Step] = []
        self.current = 0  # seq of the item being flown (MISSION_CURRENT)
        self.reached = -1  # seq of the last item reached (MISSION_ITEM_REACHED), -1: none since the start
        self.finished = False
        self.started = False  # flown since it was uploaded (MISSION_STATE_NOT_STARTED before)
        self._speed = CRUISE_MPS
        self._carrot: Vec3 = commander.home
        self._yaw = 0.0
        self._leg: tuple[Vec3, Vec3] | None = None  # (from, to) of the leg being flown
        self._since: float | None = None  # vehicle time the current item was reached (its hold time runs)
        self._descending = False
        self._blocked = False  # the leg met the fence: the carrot waits at the last point inside
        self._climb = False  # started on the ground without a takeoff item: climbing first

    # --- the mission ------------------------------------------------------------------------
    def load(self, steps: list[Step], current: int = 0) -> None:
        """Take a newly accepted mission (an empty list clears it); in flight, fly it from ``current`` on."""
        self.steps = steps
        self.current = min(max(0, current), max(0, len(steps) - 1))
        self.reached = -1
        self.finished = False
        self.started = False
        self._speed = CRUISE_MPS
        if self.commander.mode is Px4Mode.MISSION:
            why = self.refusal(self.commander.estimate, 0.0)
            if why is not None:
                self._hold(f"Mission: {why}, holding")
            else:
                self.enter(self.commander.estimate, 0.0)

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT: fly item ``seq`` next (from where the vehicle is, when in flight)."""
        self.current = seq
        self.finished = False
        self._leg = None
        self._since = None

    def revalidate(self) -> None:
        """The fence changed: a mission now leaving it is not flown any further (PX4 checks the mission again)."""
        if self.commander.mode is Px4Mode.MISSION and self.steps and not self.finished:
            why = self.refusal(self.commander.estimate, 0.0)
            if why is not None:
                self._hold(f"Mission: {why}, holding")

    def _hold(self, text: str) -> None:
        cmd = self.commander
        cmd.messages.append((4, text))
        cmd.set_mode(Px4Mode.HOLD, 0.0)

    def mission_state(self) -> int:
        """Return MISSION_CURRENT.mission_state as PX4 fills it (MISSION_STATE: 0 unknown ... 5 complete)."""
        if not self.steps:
            return 0  # MISSION_STATE_UNKNOWN (PX4: no mission)
        if self.finished:
            return 5  # COMPLETE
        if not self.started:
            return 2  # NOT_STARTED
        mode = self.commander.mode
        return 3 if mode is Px4Mode.MISSION else 4 if mode is Px4Mode.HOLD else 0  # ACTIVE, PAUSED

    # --- the commander's FlightTask for AUTO.MISSION --------------------------------------------
    lifts_off = True  # started on the floor, a mission climbs first (PX4's checkClimbRequired)

    def start(self, est: Estimate, now: float) -> "MissionFlight | str":
        """Return this flight, entered, for AUTO.MISSION (the commander's task factory), or why it cannot start."""
        why = self.refusal(est, now)
        if why is not None:
            return why
        self.enter(est, now)
        return self

    def refusal(self, est: Estimate, now: float) -> str | None:
        """Return why AUTO.MISSION cannot start now (no mission, or a leg outside the fence), or None."""
        if not self.steps:
            return "Mission start denied: no mission uploaded"
        first = 0 if self.finished else self.current
        why = path_breach(self.fence, est.pos, self._remaining(first), self.commander.home)
        return None if why is None else f"Mission start denied: {why}"

    def _remaining(self, first: int) -> list[Step]:
        steps = self.steps[first:]
        if self.commander.landed and steps and steps[0].command != NAV_TAKEOFF:
            climb = next((s.pos for s in steps if s.pos is not None), None)
            if climb is not None:  # PX4's checkClimbRequired: climb first, where the vehicle stands
                steps = [Step(-1, NAV_TAKEOFF, climb), *steps]
        return steps

    def enter(self, est: Estimate, now: float) -> None:
        """AUTO.MISSION entered: fly the current item (item 0 again after a finished mission)."""
        if self.finished:
            self.current, self.reached, self.finished = 0, -1, False
        self.started = True
        self._carrot = est.pos
        self._yaw = est.yaw
        self._leg = None
        self._since = None
        self._descending = False
        self._blocked = False
        step = self._step()
        self._climb = self.commander.landed and step is not None and step.command != NAV_TAKEOFF

    def _step(self) -> Step | None:
        return self.steps[self.current] if 0 <= self.current < len(self.steps) else None

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return what to track this tick in AUTO.MISSION (the commander's ``_target`` for that mode)."""
        for _ in range(len(self.steps) + 1):  # items that need no flight are done within the tick
            step = self._step()
            if self.finished or step is None:
                return self._standing(est, landed)
            goal = self._goal(step, est, landed)
            if goal is None:  # done at once (speed, payload)
                if step.speed_mps is not None:
                    self._speed = min(SPEED_MAX_MPS, step.speed_mps)
                self._reach(step, now)
                continue
            if self._is_reached(step, goal, est, landed):
                if self._since is None:
                    self._since = now
                    self.reached = step.seq
                if now - self._since >= step.hold_s and step.command != NAV_LOITER_UNLIM and step.autocontinue:
                    self._advance()
                    continue
            return self._fly(goal, dt, est, landed)
        return self._standing(est, landed)

    def _reach(self, step: Step, now: float) -> None:
        self.reached = step.seq
        self._advance()

    def _advance(self) -> None:
        self._leg = None
        self._since = None
        self._descending = False
        if self.current + 1 >= len(self.steps):
            self.finished = True
            where = "landed" if self.commander.landed else "holding"
            self.commander.messages.append((6, f"Mission finished, {where}"))
        else:
            self.current += 1

    def _goal(self, step: Step, est: Estimate, landed: bool) -> Vec3 | None:
        """Return where this item takes the vehicle (lab frame), or None for an item done at once."""
        home = self.commander.home
        if self._climb and step.pos is not None:
            if est.pos[2] < step.pos[2] - self._alt_acc(step.pos[2]):
                return (self._carrot[0], self._carrot[1], step.pos[2])
            self._climb = False
            self._leg = None
        if step.command == NAV_TAKEOFF and step.pos is not None:
            leg = self._leg
            start = leg[0] if leg is not None else est.pos
            return (start[0], start[1], step.pos[2])
        if step.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            xy = (step.pos[0], step.pos[1]) if step.pos is not None else (home[0], home[1])
            over = math.hypot(self._carrot[0] - xy[0], self._carrot[1] - xy[1]) < 1e-6
            if not self._descending and over and math.hypot(est.pos[0] - xy[0], est.pos[1] - xy[1]) <= min(
                    self._acceptance(step), LAND_OVER_M):
                self._descending = True  # over the point: straight down (PX4 moves to the land point first)
            return (xy[0], xy[1], home[2] - FLOOR_PUSH_M if self._descending else self._carrot[2])
        if step.command == NAV_DELAY:
            return self._carrot
        if step.command in MISSION_FRAME_COMMANDS:
            return None
        return step.pos

    def _acceptance(self, step: Step) -> float:
        return step.acceptance_m if step.acceptance_m is not None else self._param("NAV_ACC_RAD")

    def _alt_acc(self, z: float) -> float:
        # PX4 mission_block.cpp: for a takeoff lower than the altitude radius, half its height
        alt = self._param("NAV_MC_ALT_RAD")
        above = z - self.commander.home[2]
        return above / 2.0 if 0.0 < above < alt else alt

    def _is_reached(self, step: Step, goal: Vec3, est: Estimate, landed: bool) -> bool:
        if self._climb:
            return False
        if step.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
            return self._descending and landed
        if step.command == NAV_DELAY:
            return True
        if landed:
            return False
        dz = abs(est.pos[2] - goal[2])
        if step.command == NAV_TAKEOFF:
            return est.pos[2] > goal[2] - self._alt_acc(goal[2])
        return (math.hypot(est.pos[0] - goal[0], est.pos[1] - goal[1]) <= self._acceptance(step)
                and dz <= self._param("NAV_MC_ALT_RAD"))

    def _fly(self, goal: Vec3, dt: float, est: Estimate, landed: bool) -> Target:
        """Move the carrot along the straight leg to ``goal`` at the mission speed; never outside the fence."""
        if self._leg is None or self._leg[1] != goal:
            self._leg = (self._carrot, goal)
        step = self._step()
        if step is not None and step.yaw is not None:
            self._yaw = step.yaw
        c = self._carrot
        d = math.dist(c, goal)
        ds = self._speed * dt
        vel: Vec3 | None = None
        if d > 1e-9:
            k = min(1.0, ds / d)
            nxt: Vec3 = (c[0] + (goal[0] - c[0]) * k, c[1] + (goal[1] - c[1]) * k, c[2] + (goal[2] - c[2]) * k)
            if self._descending:
                nxt = (nxt[0], nxt[1], max(goal[2], c[2] - LAND_SPEED_MPS * dt))
            why = self.fence.breach(nxt)
            if why is not None:
                if not self._blocked:
                    self._blocked = True
                    self.commander.geofence_breach(f"mission target refused: {why}", self.fence.response(),
                                                   self.commander.now)
            else:
                self._blocked = False
                if k < 1.0:
                    s = self._speed if not self._descending else LAND_SPEED_MPS
                    vel = tuple((goal[i] - c[i]) / d * s for i in range(3))  # type: ignore[assignment]
                self._carrot = nxt
        if landed and self._carrot[2] <= self.commander.home[2] + OFFBOARD_TAKEOFF_M:
            return self._standing(est, landed)
        return Target(pos=self._carrot, vel=vel, yaw=self._yaw)

    def _standing(self, est: Estimate, landed: bool) -> Target:
        """Finished (or empty): hold the last target; on the ground, idle."""
        if landed and (self.finished or self._carrot[2] <= self.commander.home[2] + OFFBOARD_TAKEOFF_M):
            return Target(pos=(est.pos[0], est.pos[1], self.commander.home[2]), yaw=est.yaw, idle=True)
        return Target(pos=self._carrot, yaw=self._yaw)
