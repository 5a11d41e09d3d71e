"""PX4's commander and navigator, reduced to what a lab quadrotor does: arming, modes, takeoff, land, hold, offboard,
failsafes.

It decides, every commander tick, what the flight controller should track
(a ``Target``: position, optional velocity/acceleration feedforward, yaw, or
"motors idle on the ground"), and answers the MAVLink commands with the
MAV_RESULT PX4 gives. It knows nothing of sockets or of the simulator; the
vehicle (``firmware_model.px4.vehicle``) feeds it the estimate and applies its
target. All positions are in the z-up lab frame; time is vehicle time (s).

PX4 behaviour reproduced (Commander.cpp, navigator, mavlink_receiver.cpp):

- arming needs a valid local position and the vehicle on the ground; a
  disarm in the air is refused unless forced (param2 = 21196);
- every mode we fly needs the local position (LAND excepted); OFFBOARD also
  needs a setpoint younger than COM_OF_LOSS_T; refusals are
  TEMPORARILY_REJECTED, as PX4's "mode requirements" answer;
- AUTO.TAKEOFF climbs to MIS_TAKEOFF_ALT above home, or to NAV_TAKEOFF's
  param7 read as AMSL altitude as PX4's navigator reads it (the lab frame's
  z = 0 is ORIGIN_AMSL_M, so home is at ORIGIN_AMSL_M + home z, as
  HOME_POSITION reports), and switches to AUTO.LOITER (Hold) when within
  TAKEOFF_REACHED_M;
- AUTO.LAND descends at LAND_SPEED_MPS and disarms COM_DISARM_LAND s after
  touchdown; a vehicle armed but never flown disarms after COM_DISARM_PRFLT;
  Land without a valid local position is PX4's Descend (its failsafe fallback,
  FlightTaskDescend): no position to go to, so it brakes on the velocity
  estimate and descends on vertical speed (a target DESCEND_LEAD_M below the
  estimate with LAND_SPEED_MPS feedforward: about 0.16 m/s with pid, 0.57 m/s
  with lee), never to a dead-reckoned height that drifts with the estimate's
  velocity error;
- offboard stream loss longer than COM_OF_LOSS_T triggers COM_OBL_RC_ACT
  (0 Position, shown as POSCTL; 4 Land; 5 Hold). Position mode needs RC
  sticks: without RC (the emulator has none) PX4's failsafe falls back to
  Land, and so does this commander (``rc=False``, the default); a position
  estimate lost for longer than POS_FS_DELAY_S in the air triggers Land;
- a mode requested again while active is accepted without any new action,
  so a client's retries are harmless.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Protocol

from firmware_model.px4.geo import PX4_SITL_HOME
from firmware_model.wire.frames import Vec3
from firmware_model.wire.mavlink import (  # noqa: F401 (the commander's answers; tests import them from here)
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
)
from firmware_model.wire.px4 import Px4Mode

TAKEOFF_SPEED_MPS = 0.5  # m/s climb; PX4 MPC_TKO_SPEED is 1.5 for 1-2 kg vehicles, a 27 g one in a room climbs slower
TAKEOFF_EASE_PER_S = 1.5  # 1/s: the last metre of the climb slows as exp(-1.5 t)
LAND_SPEED_MPS = 0.4  # m/s descent; PX4 MPC_LAND_SPEED 0.7, slowed for the same reason
TAKEOFF_REACHED_M = 0.05  # m from the takeoff altitude: "reached", then Hold (PX4 uses the altitude acceptance radius)
ORIGIN_AMSL_M = PX4_SITL_HOME.alt_m  # m AMSL of the lab frame's z = 0 unless the profile's [geo] origin says
OFFBOARD_TAKEOFF_M = 0.1  # m above the ground a setpoint must ask for before a landed vehicle spins up and leaves
DESCEND_LEAD_M = 0.1  # m: in Descend the height target is this far below the estimate (a speed, not a place)
POS_FS_DELAY_S = 1.0  # s without position estimate in the air before the Land failsafe (PX4 COM_POS_FS_DELAY)
YAW_RATE_MAX = math.radians(200.0)  # rad/s, PX4 MC_YAWRATE_MAX default
VEL_CARROT_MAX_M = 0.5  # m, how far a velocity-only setpoint's integrated position may lead the estimate
OBL_ACTIONS = {0: Px4Mode.POSCTL, 4: Px4Mode.LAND, 5: Px4Mode.HOLD}  # COM_OBL_RC_ACT values we fly
OBL_NEEDS_RC = {0}  # COM_OBL_RC_ACT actions that are pilot modes: without RC PX4's failsafe lands instead


@dataclass(frozen=True)
class Estimate:
    """What the flight controller believes (lab frame)."""

    pos: Vec3  # m
    vel: Vec3  # m/s
    yaw: float  # rad, z-up
    valid: bool


@dataclass(frozen=True)
class OffboardSetpoint:
    """A SET_POSITION_TARGET_LOCAL_NED already converted to the lab frame; None = field ignored."""

    t: float  # s, vehicle time it arrived
    pos: Vec3 | None  # m
    vel: Vec3 | None  # m/s
    acc: Vec3 | None  # m/s^2
    yaw: float | None  # rad, z-up
    yaw_rate: float | None  # rad/s, z-up (counter-clockwise seen from above)
    goto_s: float | None = None  # s: a high-level goTo to ``pos`` over this duration (TYPEMASK_GOTO); None: setpoint


@dataclass(frozen=True)
class Target:
    """What the controller tracks this tick; ``idle`` means armed on the ground with motors at idle."""

    pos: Vec3
    vel: Vec3 | None = None
    acc: Vec3 | None = None
    yaw: float = 0.0
    idle: bool = False
    goto: tuple[float, float] | None = None  # (vehicle s it arrived, duration s): fly to pos by a high-level goTo


class FlightTask(Protocol):
    """What flies a mode once it is entered, as PX4's flight tasks and navigator modes do: a reposition in HOLD,
    an orbit in ORBIT, the sticks in POSCTL, a Return in AUTO.RTL (``reposition``, ``orbit``,
    ``manual_control``, ``rtl``), a mission in AUTO.MISSION (``mission_flight``); one target per tick."""

    # True: it flies from the ground too (a mission climbs first); False: while landed the commander keeps
    # the vehicle down (a goto, an orbit, the sticks or a Return never lift it off)
    lifts_off: bool

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return what to track this tick (``now`` vehicle s, ``dt`` s since the last tick)."""
        ...


# What a mode asked for by DO_SET_MODE starts: built from the estimate and vehicle time when the switch is
# asked, the task that flies it, or why the mode cannot be entered now (said; TEMPORARILY_REJECTED)
TaskFactory = Callable[[Estimate, float], "FlightTask | str"]


class Commander:
    """The mode and arming state machine; ``param`` reads a PX4 parameter by name."""

    def __init__(self, param: Callable[[str], float], home: Vec3, yaw: float = 0.0, rc: bool = False,
                 origin_amsl_m: float = ORIGIN_AMSL_M) -> None:
        self._param = param
        self.rc = rc  # True when an RC link could fly a pilot mode (never on the emulator)
        self.home = home
        self.origin_amsl_m = origin_amsl_m  # m AMSL of the lab floor (the geo-origin's altitude)
        self.mode = Px4Mode.HOLD  # PX4 SITL without RC boots showing Hold
        self.armed = False
        self.landed = True
        self.failsafe: str | None = None  # last failsafe that fired (cause)
        self.messages: list[tuple[int, str]] = []  # (MAV_SEVERITY, text) for STATUSTEXT, drained by the vehicle
        self.arm_check: Callable[[], str | None] | None = None  # the stack's own refusal (a Crazyflie's supervisor)
        self._sp: OffboardSetpoint | None = None
        self._hold: tuple[Vec3, float] = (home, yaw)
        self._takeoff_z = home[2]
        self._climb_z = home[2]
        self._land_z = home[2]
        self._descending = False  # Land without a local position: Descend (told once)
        self._carrot: Vec3 | None = None
        self._yaw_sp = yaw
        self._yaw_out = yaw
        self._armed_at = 0.0
        self._flew = False
        self._landed_since: float | None = None
        self._est_lost_since: float | None = None
        self._last_t = 0.0
        self._est = Estimate(home, (0.0, 0.0, 0.0), yaw, True)
        # why a point breaks the vehicle's geofence (None: inside, or no fence); the core sets it. A takeoff
        # whose target is outside is denied, as PX4's navigator refuses a takeoff above the geofence's ceiling
        self.fence_breach: Callable[[Vec3], str | None] = lambda p: None
        self.task: FlightTask | None = None  # what flies the mode now (None: the commander's own target)
        # the modes a flight task flies when asked for (POSCTL, MISSION, RTL); the core fills it
        self.tasks: dict[Px4Mode, TaskFactory] = {}

    @property
    def estimate(self) -> Estimate:
        """Return the estimate of the last commander tick."""
        return self._est

    @property
    def now(self) -> float:
        """Return the vehicle time of the last commander tick (s)."""
        return self._last_t

    # --- inputs ----------------------------------------------------------------------------
    def _say(self, severity: int, text: str) -> None:
        self.messages.append((severity, text))

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """Record a setpoint of the offboard stream (used only while in OFFBOARD, as PX4)."""
        prev = self._sp
        self._sp = sp
        if sp.pos is None and (prev is None or prev.pos is not None):
            self._carrot = None  # a velocity stream (re)starts from where the vehicle is

    @property
    def setpoint_t(self) -> float | None:
        """Return the vehicle time the last offboard setpoint arrived (s), None before the first."""
        return None if self._sp is None else self._sp.t

    def offboard_alive(self, now: float) -> bool:
        """Return True if the last setpoint is younger than COM_OF_LOSS_T."""
        return self._sp is not None and now - self._sp.t <= self._param("COM_OF_LOSS_T")

    # --- commands --------------------------------------------------------------------------
    def arm(self, now: float) -> int:
        """Arm (MAV_CMD_COMPONENT_ARM_DISARM param1 = 1); return the MAV_RESULT."""
        if self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.landed:
            self._say(4, "Arming denied: not landed")
            return MAV_RESULT_DENIED
        if not self._est.valid:
            self._say(4, "Arming denied: no local position estimate")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode is Px4Mode.OFFBOARD and not self.offboard_alive(now):
            self._say(4, "Arming denied: offboard mode without setpoint stream")
            return MAV_RESULT_TEMPORARILY_REJECTED
        why = self.arm_check() if self.arm_check is not None else None
        if why:
            self._say(4, f"Arming denied: {why}")
            return MAV_RESULT_DENIED
        self.armed = True
        self._armed_at = now
        self._flew = False
        self._landed_since = None
        self.failsafe = None
        self._hold = (self._est.pos, self._est.yaw)
        self._yaw_sp = self._est.yaw
        if self.mode is Px4Mode.TAKEOFF:
            self._start_takeoff(None)
        self._say(6, "Armed")
        return MAV_RESULT_ACCEPTED

    def disarm(self, force: bool, reason: str = "by command") -> int:
        """Disarm; refused in the air unless ``force``; return the MAV_RESULT."""
        if not self.armed:
            return MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self._say(4, "Disarming denied: not landed")
            return MAV_RESULT_DENIED
        self.armed = False
        self._say(6, f"Disarmed {reason}")
        return MAV_RESULT_ACCEPTED

    def set_mode(self, mode: Px4Mode, now: float) -> int:
        """Switch to ``mode`` if PX4 would; return the MAV_RESULT."""
        if mode is self.mode:
            return MAV_RESULT_ACCEPTED  # a retry, or a no-op: nothing new happens
        if mode is not Px4Mode.LAND and not self._est.valid:
            self._say(4, f"Switching to {mode.name} denied: no local position estimate")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if mode is Px4Mode.OFFBOARD and not self.offboard_alive(now):
            self._say(4, "Switching to OFFBOARD denied: no offboard setpoint stream")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if mode is Px4Mode.TAKEOFF and self._takeoff_denied(None):
            return MAV_RESULT_DENIED
        factory = self.tasks.get(mode)
        if factory is None and mode not in (Px4Mode.OFFBOARD, Px4Mode.TAKEOFF, Px4Mode.HOLD, Px4Mode.LAND):
            return MAV_RESULT_UNSUPPORTED  # a mode nothing flies here (ORBIT only by DO_ORBIT)
        task = None if factory is None else factory(self._est, now)
        if isinstance(task, str):
            self._say(4, task)
            return MAV_RESULT_TEMPORARILY_REJECTED
        self._enter(mode, task)
        return MAV_RESULT_ACCEPTED

    @property
    def home_amsl(self) -> float:
        """Return home's altitude AMSL (m), as HOME_POSITION reports it."""
        return self.origin_amsl_m + self.home[2]

    def takeoff(self, altitude: float) -> int:
        """Return the MAV_RESULT of NAV_TAKEOFF: climb to ``altitude`` AMSL (m); NaN: MIS_TAKEOFF_ALT above home."""
        if not self.armed:
            self._say(4, "Takeoff denied: arm first")
            return MAV_RESULT_DENIED
        if not self._est.valid:
            self._say(4, "Takeoff denied: no local position estimate")
            return MAV_RESULT_TEMPORARILY_REJECTED
        if math.isfinite(altitude) and altitude - self.home_amsl <= OFFBOARD_TAKEOFF_M:
            self._say(4, f"Takeoff denied: altitude {altitude:.2f} m AMSL is {altitude - self.home_amsl:.2f} m "
                         f"above home (home {self.home_amsl:.2f} m AMSL)")
            return MAV_RESULT_DENIED
        if self.mode is Px4Mode.TAKEOFF:
            return MAV_RESULT_ACCEPTED
        target_z = altitude - self.origin_amsl_m if math.isfinite(altitude) else None
        if self._takeoff_denied(target_z):
            return MAV_RESULT_DENIED
        self.mode = Px4Mode.TAKEOFF
        self.task = None
        self._start_takeoff(target_z)
        return MAV_RESULT_ACCEPTED

    def _takeoff_denied(self, target_z: float | None) -> bool:
        """Say and return True when a climb to ``target_z`` (None: MIS_TAKEOFF_ALT above home) leaves the fence."""
        z = self.home[2] + self._param("MIS_TAKEOFF_ALT") if target_z is None else target_z
        why = self.fence_breach((self._est.pos[0], self._est.pos[1], z))
        if why is not None:
            self._say(4, f"Takeoff denied: target z = {z:.2f} m: geofence: {why}")
        return why is not None

    def land(self) -> int:
        """MAV_CMD_NAV_LAND: descend where the vehicle is and disarm after touchdown; return the MAV_RESULT."""
        if self.mode is not Px4Mode.LAND:
            self._enter(Px4Mode.LAND)
        return MAV_RESULT_ACCEPTED

    def fly(self, mode: Px4Mode, task: FlightTask) -> None:
        """Enter ``mode`` (HOLD, POSCTL or ORBIT) flown by ``task`` (a reposition, an orbit)."""
        if mode is not self.mode:
            self._enter(mode, task)
        self.task = task

    # --- the state machine -----------------------------------------------------------------
    def _enter(self, mode: Px4Mode, task: FlightTask | None = None) -> None:
        self.mode = mode
        self.task = task
        est = self._est
        if mode in (Px4Mode.HOLD, Px4Mode.POSCTL, Px4Mode.ORBIT):
            self._hold = (est.pos, est.yaw)
        elif mode is Px4Mode.TAKEOFF:
            self._start_takeoff(None)
        elif mode is Px4Mode.LAND:
            self._begin_landing()
        elif mode is Px4Mode.OFFBOARD:
            self._yaw_sp = est.yaw
            self._carrot = None

    def _begin_landing(self) -> None:
        est = self._est
        self._land_z = est.pos[2]
        self._hold = (est.pos, est.yaw)
        self._descending = False

    @property
    def landing(self) -> bool:
        """Return True while the vehicle is to descend and land where it is (AUTO.LAND, AUTO.RTL over home)."""
        return self.mode is Px4Mode.LAND or (self.mode is Px4Mode.RTL and self.task is None)

    def descend_here(self) -> None:
        """Land where the vehicle is, as AUTO.LAND does, without leaving the mode (AUTO.RTL's last phase)."""
        self.task = None
        self._begin_landing()

    def _start_takeoff(self, target_z: float | None) -> None:
        """Climb to lab height ``target_z`` (m, z up), or MIS_TAKEOFF_ALT above home when None."""
        est = self._est
        self._takeoff_z = self.home[2] + self._param("MIS_TAKEOFF_ALT") if target_z is None else target_z
        self._climb_z = est.pos[2]
        self._hold = ((est.pos[0], est.pos[1], self._takeoff_z), est.yaw)

    def geofence_breach(self, cause: str, mode: Px4Mode | None, now: float) -> None:
        """React to a geofence breach as GF_ACTION says: ``mode`` (Hold, Land), or a warning only (None)."""
        if mode is None:
            self._say(4, f"Geofence: {cause}")
        elif self.armed and not self.landed and self.mode is not mode and self.mode is not Px4Mode.LAND:
            self._failsafe(f"geofence: {cause}", mode, now)

    def _failsafe(self, cause: str, mode: Px4Mode, now: float) -> None:
        self.failsafe = cause
        self._enter(mode)
        self._say(2, f"Failsafe: {cause}: {mode.name}")

    def update(self, now: float, est: Estimate, landed: bool) -> Target | None:
        """Advance the state machine to ``now``; return what to track, or None when disarmed (motors off)."""
        dt = max(0.0, now - self._last_t)
        self._last_t = now
        self._est = est
        self.landed = landed
        if not est.valid:
            self._est_lost_since = now if self._est_lost_since is None else self._est_lost_since
        else:
            self._est_lost_since = None
        if not self.armed:
            return None
        if landed:
            if self._landed_since is None:
                self._landed_since = now
            after = now - self._landed_since
            # PX4 Commander::checkForAutoDisarm: COM_DISARM_LAND only once it has taken off since arming; armed in
            # LAND (or any mode) and never flown, it is COM_DISARM_PRFLT, the preflight timeout
            if self._flew:
                limit = self._param("COM_DISARM_LAND")
                if limit > 0.0 and after >= limit:
                    self.disarm(True, "after landing (COM_DISARM_LAND)")
                    return None
            limit = self._param("COM_DISARM_PRFLT")
            if not self._flew and limit > 0.0 and now - self._armed_at >= limit and self.mode is not Px4Mode.TAKEOFF:
                self.disarm(True, "preflight timeout (COM_DISARM_PRFLT)")
                return None
        else:
            self._flew = True
            self._landed_since = None
        if self.mode is Px4Mode.OFFBOARD and not self.offboard_alive(now):
            code = int(self._param("COM_OBL_RC_ACT"))
            action = OBL_ACTIONS.get(code, Px4Mode.LAND)
            if code in OBL_NEEDS_RC and not self.rc:
                action = Px4Mode.LAND  # PX4: a pilot mode without sticks is not available; the fallback lands
            self._failsafe("offboard lost", action, now)
        if (self._est_lost_since is not None and not landed and self.mode is not Px4Mode.LAND
                and now - self._est_lost_since > POS_FS_DELAY_S):
            self._failsafe("no local position", Px4Mode.LAND, now)
        target = self._target(now, dt, est, landed)
        # PX4 keeps the heading while on the ground and turns at most MC_YAWRATE_MAX in the air; the
        # Crazyflie's yaw loop would otherwise saturate its mixer and could not lift off
        if landed or target.idle:
            self._yaw_out = est.yaw
        else:
            err = math.atan2(math.sin(target.yaw - self._yaw_out), math.cos(target.yaw - self._yaw_out))
            step = YAW_RATE_MAX * dt
            self._yaw_out = self._yaw_out + max(-step, min(step, err))
        return Target(target.pos, target.vel, target.acc, self._yaw_out, target.idle, target.goto)

    def _target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        ground = Target(pos=(est.pos[0], est.pos[1], self.home[2]), yaw=est.yaw, idle=True)
        mode = self.mode
        if mode is Px4Mode.TAKEOFF:
            # climb at TAKEOFF_SPEED_MPS, then ease in (PX4's takeoff is a smooth, jerk-limited trajectory too)
            remaining = self._takeoff_z - self._climb_z
            speed = min(TAKEOFF_SPEED_MPS, TAKEOFF_EASE_PER_S * remaining)
            self._climb_z = self._takeoff_z if remaining < 1e-3 else self._climb_z + speed * dt
            (hx, hy, _), yaw = self._hold
            if abs(est.pos[2] - self._takeoff_z) < TAKEOFF_REACHED_M and self._climb_z >= self._takeoff_z:
                self.mode, self.task = Px4Mode.HOLD, None
                self._say(6, "Takeoff reached, holding")
            vz = speed if self._climb_z < self._takeoff_z else 0.0
            return Target(pos=(hx, hy, self._climb_z), vel=(0.0, 0.0, vz), yaw=yaw)
        task = self.task
        if task is not None and (task.lifts_off or not landed):
            return task.target(now, dt, est, landed)
        if mode in (Px4Mode.HOLD, Px4Mode.POSCTL, Px4Mode.ORBIT):
            if landed and not self._airborne_target(self._hold[0]):
                return ground
            pos, yaw = self._hold
            return Target(pos=pos, yaw=yaw)
        if mode in (Px4Mode.LAND, Px4Mode.RTL):  # RTL without its task: landing over home
            if landed:
                return ground
            (hx, hy, _), yaw = self._hold
            if est.valid:
                floor = self.home[2] - 0.5  # below the floor, so the controller pushes down until touchdown
                self._land_z = max(floor, self._land_z - LAND_SPEED_MPS * dt)
            else:
                hx, hy = self._descend(est)
            return Target(pos=(hx, hy, self._land_z), vel=(0.0, 0.0, -LAND_SPEED_MPS), yaw=yaw)
        return self._offboard_target(dt, est, landed, ground)

    def _descend(self, est: Estimate) -> tuple[float, float]:
        """Turn Land into Descend while the estimate is invalid; return the horizontal target (the estimate's own).

        The targets follow the estimate, so the controllers see no position error to fly to and
        act on the velocity estimate alone: the estimate's velocity error (a stale fix, dead-reckoned)
        makes the vehicle drift by that error, not climb away from the floor.
        """
        if not self._descending:
            self._descending = True
            self._say(4, "Failsafe: no local position: Descend")
        self._land_z = est.pos[2] - DESCEND_LEAD_M  # no floor: a drifting estimate may read below it
        return est.pos[0], est.pos[1]

    def _airborne_target(self, pos: Vec3) -> bool:
        return pos[2] > self.home[2] + OFFBOARD_TAKEOFF_M

    def _offboard_target(self, dt: float, est: Estimate, landed: bool, ground: Target) -> Target:
        sp = self._sp
        assert sp is not None  # OFFBOARD is entered only with a live stream
        if sp.yaw is not None:
            self._yaw_sp = sp.yaw
        elif sp.yaw_rate is not None:
            self._yaw_sp = math.atan2(math.sin(self._yaw_sp + sp.yaw_rate * dt),
                                      math.cos(self._yaw_sp + sp.yaw_rate * dt))
        if sp.pos is not None:
            pos = sp.pos
        else:
            vel = sp.vel or (0.0, 0.0, 0.0)
            cx, cy, cz = self._carrot or est.pos
            c: Vec3 = (cx + vel[0] * dt, cy + vel[1] * dt, cz + vel[2] * dt)
            lead = math.dist(c, est.pos)
            if lead > VEL_CARROT_MAX_M:  # keep the integrated position on a leash, or it winds up
                k = VEL_CARROT_MAX_M / lead
                ex, ey, ez = est.pos
                c = (ex + (c[0] - ex) * k, ey + (c[1] - ey) * k, ez + (c[2] - ez) * k)
            self._carrot = c
            pos = c
        if landed and not self._airborne_target(pos) and not (sp.vel is not None and sp.vel[2] > 0.05):
            return ground
        return Target(pos=pos, vel=sp.vel, acc=sp.acc, yaw=self._yaw_sp,
                      goto=None if sp.goto_s is None else (sp.t, sp.goto_s))
