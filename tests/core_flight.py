"""A flight against the vehicle core in lockstep: the test is the host and the clock (no process, no socket).

``CoreFlight`` drives ``firmware_model.px4.core.VehicleCore`` (PX4's commander, the parameter table and the
emulated Crazyflie's flight stack) as `hil emulate`'s loop does, one commander tick (5 ms of vehicle time) at a
time, but only when the test asks: vehicle time advances exactly as far as the test consumes it, so a starved
CPU slows the test and never changes what it sees. Commands and parameters go to the core as the MAVLink
handlers hand them over (``firmware_model.px4.handlers``); setpoints as OFFBOARD setpoints at the replay's rate.
"""

from __future__ import annotations

import math

from firmware_model.px4.commander import MAV_RESULT_ACCEPTED, OffboardSetpoint
from firmware_model.px4.core import CoreConfig, VehicleCore
from firmware_model.px4.geofence import FenceBox
from firmware_model.wire.px4 import Px4Mode
from trajectories.errors import FlightAborted

COMMANDER_S = 0.005  # s of vehicle time per commander tick (firmware_model.px4.vehicle COMMANDER_TICKS)

Vec3 = tuple[float, float, float]


class CoreFlight:
    """One vehicle core, flown by the test."""

    def __init__(self, controller: str = "pid", fence: FenceBox | None = None) -> None:
        self.core = VehicleCore(CoreConfig(controller=controller, fence=fence))
        self.run(0.05)  # a first estimate: the commander arms only on a valid one

    @property
    def t(self) -> float:
        """Return vehicle time (s)."""
        return self.core.t

    def run(self, seconds: float) -> None:
        """Advance the vehicle by ``seconds`` of vehicle time, commander tick by commander tick."""
        end = self.core.t + seconds - 1e-9
        while self.core.t < end:
            self.core.stack.advance_to(self.core.t + COMMANDER_S)
            self.core.tick()

    def position(self) -> Vec3:
        """Return the vehicle's estimated position (lab z-up, m), as LOCAL_POSITION_NED reports it."""
        return tuple(self.core.stack.estimate().pos)

    def take_off(self) -> None:
        """Arm, take off to MIS_TAKEOFF_ALT and settle in HOLD (as `hil fly`'s preflight leaves the vehicle)."""
        cmd = self.core.commander
        assert cmd.arm(self.t) == MAV_RESULT_ACCEPTED and cmd.takeoff(math.nan) == MAV_RESULT_ACCEPTED
        for _ in range(200):
            self.run(0.05)
            if cmd.mode is Px4Mode.HOLD:
                break
        assert cmd.mode is Px4Mode.HOLD, cmd.mode
        self.run(1.0)

    def setpoint(self, pos: Vec3) -> None:
        """Hand one position setpoint (lab z-up, m) to the commander, as SET_POSITION_TARGET_LOCAL_NED does."""
        self.core.offboard_setpoint(OffboardSetpoint(self.t, pos, None, None, 0.0, None))

    def offboard(self, pos: Vec3) -> None:
        """Start the setpoint stream at ``pos`` and switch to OFFBOARD."""
        self.setpoint(pos)
        assert self.core.commander.set_mode(Px4Mode.OFFBOARD, self.t) == MAV_RESULT_ACCEPTED

    def set_param(self, name: str, value: float) -> float:
        """PARAM_SET as the vehicle answers it: the value it keeps; FlightAborted when it refused the new one."""
        why = self.core.params.set(name, value)
        kept = self.core.params.get(name)
        if why is not None:
            raise FlightAborted(f"PARAM_SET {name} = {value:g} refused (the vehicle keeps {kept:g})")
        return kept
