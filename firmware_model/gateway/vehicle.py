"""The gateway: the PX4-like vehicle (firmware_model.px4.vehicle, its commander, modes, failsafes, params,
telemetry, links, unchanged) flying a ``CflibCrazyflie`` instead of the emulated stack.

What the gateway adds on top, per commander tick: the core's TAKEOFF and LAND hand over to the
Crazyflie's high-level commander; the stack's notices become PX4 behaviour with a STATUSTEXT reason
(a refused arm disarms, a lost link or a low battery is a Land failsafe; the Crazyflie's own
watchdog acts underneath); and a new offboard setpoint is ticked through at once, so it leaves as
CRTP within the input cycle instead of waiting for the next 5 ms tick.
"""

from __future__ import annotations

from firmware_model.gateway.stack import CflibCrazyflie
from firmware_model.px4.commander import OffboardSetpoint
from firmware_model.px4.vehicle import Vehicle, VehicleConfig
from firmware_model.wire.px4 import FlightMode

_HL_MODES = (FlightMode.TAKEOFF, FlightMode.LAND)


class GatewayVehicle(Vehicle):
    """A MAVLink vehicle on instance N's PX4 SITL ports whose flight stack is the Crazyflie behind ``stack``."""

    def __init__(self, config: VehicleConfig, stack: CflibCrazyflie) -> None:
        self.cflib = stack
        super().__init__(config, stack)
        self._last_sp: OffboardSetpoint | None = None
        self._was_armed = False

    def _notices(self) -> None:
        cmd, stack, now = self.core.commander, self.cflib, self.core.t
        while stack.notices:
            text = stack.notices.pop(0)
            if "refused to arm" in text:
                cmd._say(4, f"Arming denied: {text}")
                cmd.disarm(True, "(Crazyflie refused)")
            elif cmd.armed and not cmd.landed and cmd.mode is not FlightMode.LAND:
                cmd._failsafe(text, FlightMode.LAND, now)
            else:
                cmd._say(4, text)

    def _commander_tick(self) -> None:
        cmd = self.core.commander
        self.cflib.in_hl_mode = cmd.mode in _HL_MODES
        self.cflib.takeoff_z = getattr(cmd, "_takeoff_z", None)
        self._notices()
        super()._commander_tick()
        if cmd.armed and not self._was_armed:
            self.cflib.request_arming()  # PX4 armed: the Crazyflie's supervisor must agree
        self._was_armed = cmd.armed

    def _read_input(self, now: float) -> None:
        super()._read_input(now)
        sp = self.core.commander._sp
        if sp is not self._last_sp:
            self._last_sp = sp
            if self.core.commander.mode is FlightMode.OFFBOARD and self.core.commander.armed:
                self.core.tick()  # the new target leaves as CRTP now
