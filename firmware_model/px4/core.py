"""The PX4-like vehicle without sockets or a wall clock: the state the MAVLink handlers read and write.

``VehicleCore`` holds the commander (PX4's behaviour), the parameter table and
the ``FlightStack`` that flies (``firmware_model.px4.stack``). It advances only
when told: ``tick()`` is one commander cycle at the stack's vehicle time. The
wall-clock loop and the UDP links are ``firmware_model.px4.vehicle``; the
message handlers (``firmware_model.px4.handlers``) depend on this core and on
the links they answer on, never on the loop.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from functools import partial

from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2
from firmware_model.px4 import manual_control, orbit, reposition, rtl, telemetry
from firmware_model.px4.commander import OBL_ACTIONS, Commander, Estimate, OffboardSetpoint
from firmware_model.px4.geo import PX4_SITL_HOME, GeoOrigin
from firmware_model.px4.geofence import GF_ACTION_DEFAULT, GF_ACTIONS, FenceBox, VehicleFence
from firmware_model.px4.mission import MissionManager
from firmware_model.px4.mission_flight import NAV_ACC_RAD_M, NAV_MC_ALT_RAD_M
from firmware_model.px4.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, Param, ParamTable, one_of
from firmware_model.px4.stack import EmulatedCrazyflie, FlightStack
from firmware_model.wire import mavlink
from firmware_model.wire.frames import Vec3, yaw_of_quat
from firmware_model.wire.px4 import Px4Mode


@dataclass(frozen=True)
class CoreConfig:
    """What the core needs of `hil emulate`'s configuration."""

    sysid: int = 1  # MAVLink system id (1 + instance, as PX4 SITL)
    controller: str = "pid"
    params: CrazyflieParams = field(default_factory=crazyflie2)
    estimate: EstimateModel = field(default_factory=EstimateModel)  # mocap and link delays ([estimate])
    external_estimate: bool = False  # True: the estimate comes from ODOMETRY (--mocap zenoh), not the stack's model
    estimate_dropout: tuple[float, float] | None = None  # (start, duration) s of vehicle time
    start_pos: Vec3 = (0.0, 0.0, 0.0)  # m, lab frame: where the vehicle boots on the floor
    seed: int = 0
    geo: GeoOrigin = PX4_SITL_HOME  # where the lab's origin is on Earth (GLOBAL_POSITION_INT, HOME_POSITION)
    fence: FenceBox | None = None  # the lab's box (`hil emulate --profile`); None: PX4's GF_MAX_* cylinder only


class VehicleCore:
    """The commander, parameters and flight stack of one PX4-like vehicle; socket-free, clock-free."""

    def __init__(self, config: CoreConfig, stack: FlightStack | None = None) -> None:
        c = config
        self.config = config
        self.home: Vec3 = (c.start_pos[0], c.start_pos[1], c.params.ground_z)
        self.stack: FlightStack = stack if stack is not None else EmulatedCrazyflie(
            c.params, c.controller, self.home, seed=c.seed, external_estimate=c.external_estimate, estimate=c.estimate)
        self.commander = Commander(self._param, self.home, origin_amsl_m=c.geo.alt_m)
        self.params = build_params(self)
        self.fence = VehicleFence(c.fence, self._param, self.home)
        self.commander.fence_breach = self.fence.breach  # a takeoff above the ceiling is denied, not flown
        # the mission protocol and AUTO.MISSION (firmware_model.px4.mission)
        self.missions = MissionManager(c.sysid, self.commander, self.fence, self._param, c.geo)
        self.commander.tasks[Px4Mode.MISSION] = self.missions.flight.start
        self.sticks = manual_control.Sticks()  # the last MANUAL_CONTROL (the handlers fill it)
        self.commander.tasks[Px4Mode.POSCTL] = lambda est, now: manual_control.PositionMode(
            self.sticks, self._param, self.fence.clamp, lambda: self.t, est)
        self.commander.tasks[Px4Mode.RTL] = lambda est, now: rtl.start(self, est, now)
        self._outside: str | None = None  # the breach the vehicle's position is in, reacted to once
        self.est_valid = True
        self._frozen = False  # the estimate dead-reckoning through a --estimate-dropout window
        self._told = (self.commander.mode, self.commander.landing)  # the last mode the stack was told of

    @property
    def sysid(self) -> int:
        """Return the MAVLink system id."""
        return self.config.sysid

    @property
    def t(self) -> float:
        """Return vehicle time (s since boot)."""
        return self.stack.t

    @property
    def geo(self) -> GeoOrigin:
        """Return where the lab's origin is on Earth."""
        return self.config.geo

    def _param(self, name: str) -> float:
        return self.params.get(name)

    def _in_dropout(self, t: float) -> bool:
        d = self.config.estimate_dropout
        return d is not None and not self.config.external_estimate and d[0] <= t < d[0] + d[1]

    def tick(self) -> None:
        """One commander cycle now: read the estimate, let the commander decide, apply its target to the stack."""
        stack = self.stack
        t = self.t
        est = stack.estimate()
        dropout = self._in_dropout(t)
        if dropout and not self._frozen:
            # no more position fixes, as with lost mocap: the estimate dead-reckons from the last; invalid at once
            self._frozen = True
            stack.set_external_estimate(est.pos, est.vel)
            stack.use_external_estimate(True)
        elif self._frozen and not dropout:
            self._frozen = False
            stack.use_external_estimate(False)
        valid = stack.estimate_valid and not dropout
        self.est_valid = valid
        cmd = self.commander
        cmd.rc = self.sticks.live(t, self._param("COM_RC_LOSS_T"))  # MANUAL_CONTROL is PX4's virtual RC
        if cmd.armed:
            self._check_fence(est.pos, est.landed)
        target = cmd.update(t, Estimate(est.pos, est.vel, yaw_of_quat(*est.quat), valid), est.landed)
        if target is None or target.idle:
            if stack.armed:
                stack.disarm()  # motors stopped: disarmed, or armed and idle on the floor
        else:
            if not stack.armed:
                stack.arm()
            go_to = getattr(stack, "go_to", None) if target.goto is not None else None
            if go_to is not None and target.goto is not None:
                go_to(target.pos, target.yaw, target.goto[1], target.goto[0])  # a high-level goTo, sent once
            else:
                stack.set_setpoint(target.pos, target.vel, target.acc, target.yaw)
        told = (cmd.mode, cmd.landing)
        if told != self._told:  # a mode entered by a command or by the commander itself, or RTL's landing
            self._told = told
            self._tell_stack(cmd.mode, cmd.landing, target)

    def offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """Hand an offboard setpoint to the commander, unless its position is outside the geofence.

        A refused setpoint is not used (the last accepted one stays) and GF_ACTION applies.
        """
        if sp.pos is not None:
            why = self.fence.breach(sp.pos)
            if why is not None:
                self.commander.geofence_breach(f"setpoint refused: {why}", self.fence.response(), self.t)
                return
        self.commander.offboard_setpoint(sp)

    def _check_fence(self, pos: Vec3, landed: bool) -> None:
        why = None if landed else self.fence.breach(pos)
        if why is not None and self._outside is None:
            self.commander.geofence_breach(why, self.fence.response(), self.t)
        self._outside = why

    def _tell_stack(self, mode: Px4Mode, landing: bool, target) -> None:
        if mode is Px4Mode.TAKEOFF and target is not None:
            self.stack.takeoff(target.pos[2])
        elif landing:  # AUTO.LAND, or AUTO.RTL over home: a Crazyflie behind the gateway lands on its own
            self.stack.land()

    def landed_state(self) -> int:
        """Return EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)."""
        cmd = self.commander
        if cmd.landed:
            return mavlink.LANDED_ON_GROUND
        if cmd.mode is Px4Mode.TAKEOFF:
            return mavlink.LANDED_TAKEOFF
        if cmd.landing:
            return mavlink.LANDED_LANDING
        return mavlink.LANDED_IN_AIR

    def snapshot(self, load: float = 0.0) -> telemetry.Snapshot:
        """Return the telemetry snapshot of now (``load``: the loop's busy fraction, SYS_STATUS.load)."""
        cmd = self.commander
        snap = telemetry.Snapshot(self.t, self.stack.estimate(), self.est_valid, cmd.armed, cmd.mode,
                                  self.landed_state(), self.home, load, self.config.geo)
        snap.fence_enabled, snap.fence_ok = self.fence.enabled, self._outside is None
        snap.magnetometer = self._param("SYS_HAS_MAG") > 0
        if cmd.mode is Px4Mode.ORBIT and isinstance(cmd.task, orbit.Orbit):
            snap.orbit = cmd.task.status()
        volts = getattr(self.stack, "battery_v", None)  # not part of FlightStack: only a stack with a battery has it
        if volts is not None:
            snap.battery_mv = int(round(volts * 1000.0))
        return snap


def build_params(core: VehicleCore) -> ParamTable:
    """Return the vehicle's parameter table: PX4's commander parameters, the controller choice and all gains."""
    stack = core.stack
    names = stack.controllers

    def controller_check(value: float) -> str | None:
        # in flight too, as the firmware's stabilizer.controller: the new controller takes over with fresh
        # memory (`hil fly --lag-switch` relies on it)
        return one_of(*range(len(names)))(value)

    sysid = core.config.sysid
    real, i32 = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT32
    params = [
        # PX4 defaults and ranges (PX4 parameter reference) unless a lab quadrotor needs otherwise
        Param("MIS_TAKEOFF_ALT", real, 1.0, min=0.2, max=10.0, unit="m",
              description="Take-off altitude (PX4 2.5; a room is lower)"),
        Param("COM_OF_LOSS_T", real, 1.0, min=0.0, max=60.0, unit="s", description="Offboard loss time-out (PX4 1.0)"),
        Param("COM_OBL_RC_ACT", i32, 0.0, one_of(*OBL_ACTIONS), min=0, max=7,
              description="Offboard loss action (PX4 0)"),
        Param("COM_DISARM_LAND", real, 2.0, min=-1.0, max=20.0, unit="s", description="Disarm after landing (PX4 2.0)"),
        Param("COM_DISARM_PRFLT", real, 10.0, min=-1.0, max=60.0, unit="s",
              description="Disarm if no take-off (PX4 10)"),
        Param("MAV_SYS_ID", i32, float(sysid), one_of(sysid), min=1, max=250,
              description="System id (set by --instance)"),
        Param("CF_CONTROLLER", i32, float(names.index(stack.controller)),
              controller_check, lambda value: stack.switch_controller(names[int(value)]),
              min=0, max=len(names) - 1, description=f"Controller: {', '.join(names)}"),
        Param("GF_ACTION", i32, float(GF_ACTION_DEFAULT), one_of(*GF_ACTIONS), min=0, max=5,
              description="Geofence action: 0 none, 1 warning, 2 Hold (PX4 default), 3 Return (lands), 5 Land"),
        Param("GF_MAX_HOR_DIST", real, 0.0, min=0.0, max=10000.0, unit="m",
              description="Max distance from home (0: off)"),
        Param("GF_MAX_VER_DIST", real, 0.0, min=0.0, max=10000.0, unit="m",
              description="Max height above home (0: off)"),
        Param("NAV_ACC_RAD", real, NAV_ACC_RAD_M, min=0.05, max=200.0, unit="m",
              description="Mission waypoint acceptance radius unless the item gives one (PX4 10)"),
        Param("NAV_MC_ALT_RAD", real, NAV_MC_ALT_RAD_M, min=0.05, max=200.0, unit="m",
              description="Mission waypoint altitude acceptance radius (PX4 0.8)"),
        # PX4 SITL's simulated compass (PX4 default 1): the emulated Crazyflie's heading is simulated as a
        # compass-aided PX4's is, so SYS_STATUS reports a magnetometer (MAVSDK's health waits for it); a real
        # Crazyflie (the gateway) has none: 0, as a PX4 vehicle without one (magnetometerCheck.cpp)
        Param("SYS_HAS_MAG", i32, 1.0 if isinstance(stack, EmulatedCrazyflie) else 0.0, one_of(0, 1), min=0, max=1,
              description="Number of magnetometers (0: none; SYS_STATUS then reports none)"),
        *(copy.copy(p) for p in (*reposition.PARAMS, *orbit.PARAMS, *manual_control.PARAMS)),
    ]
    own = {p.name for p in params}
    meta = getattr(stack, "parameter_meta", None)  # (min, max, unit, description) per gain, when the stack knows them
    for name, value in stack.parameters().items():
        if name in own:
            raise ValueError(f"flight stack parameter {name!r} collides with the vehicle's own")
        lo, hi, unit, text = meta(name) if meta is not None else (-math.inf, math.inf, "", "")
        params.append(Param(name, real, value, None, partial(stack.set_param, name),
                            min=lo, max=hi, unit=unit, description=text))
    return ParamTable(params)
