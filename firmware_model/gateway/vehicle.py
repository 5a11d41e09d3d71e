"""The gateway: the PX4-like vehicle (firmware_model.px4.vehicle, its commander, modes, failsafes, params,
telemetry, links, unchanged) flying a ``CflibCrazyflie`` instead of the emulated stack.

What the gateway adds on top, per commander tick: the core's TAKEOFF and LAND hand over to the
Crazyflie's high-level commander; the stack's notices become PX4 behaviour with a STATUSTEXT reason
(a refused arm disarms, a lost link or a low battery is a Land failsafe; the Crazyflie's own
watchdog acts underneath; a lost link and its return are also one line each to ``report``); a link
that comes back while the vehicle is landing in the air gets the landing again (what was sent
while it was lost never arrived, and the low-level setpoint left in force would age into the
watchdog's shutdown); a locked, crashed or tumbled supervisor refuses ARM with its reason;
and a new offboard setpoint is ticked through at once, so it leaves as CRTP within the input cycle
instead of waiting for the next 5 ms tick.

Stopping (``stop_now``, asked every loop cycle with the signals received so far): a gateway
stopped in flight lands first (a Land failsafe flown by the high-level commander, held against any
other mode) and stops once disarmed on the ground; a second signal stops at once, and closing the
stack then stops the motors wherever the vehicle is.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from firmware_model.gateway.stack import CflibCrazyflie
from firmware_model.px4.commander import OffboardSetpoint
from firmware_model.px4.vehicle import Vehicle, VehicleConfig
from firmware_model.wire.px4 import Px4Mode

_HL_MODES = (Px4Mode.TAKEOFF, Px4Mode.LAND)


class GatewayVehicle(Vehicle):
    """A MAVLink vehicle on instance N's PX4 SITL ports whose flight stack is the Crazyflie behind ``stack``."""

    def __init__(self, config: VehicleConfig, stack: CflibCrazyflie,
                 report: Callable[[str], None] | None = None) -> None:
        """``report``: where the link's loss and return are told, one line each (`hil gateway`: stderr)."""
        self.cflib = stack
        self.report = report
        super().__init__(config, stack)
        self._last_sp: OffboardSetpoint | None = None
        self._was_armed = False
        self._stopping: str | None = None  # why the gateway is landing to stop (the first signal)
        self.core.commander.arm_check = lambda: (f"Crazyflie refused to arm: {why}"
                                                 if (why := stack.arm_problem()) else None)

    def stop_now(self, signals: Sequence[str]) -> bool:
        """Return True when the loop may end: at once if nothing flies or on a second signal, else once landed."""
        if not signals:
            return False
        cmd = self.core.commander
        if len(signals) > 1 or not cmd.armed or cmd.landed:
            return True
        if self._stopping is None:
            self._stopping = f"gateway stopping ({signals[0]})"
        if cmd.mode is not Px4Mode.LAND:  # entered now, or again if a client switched away
            cmd._failsafe(self._stopping, Px4Mode.LAND, self.core.t)
        return False

    @property
    def landing_to_stop(self) -> bool:
        """True once a signal made the gateway land before stopping."""
        return self._stopping is not None

    def _notices(self) -> None:
        cmd, stack, now = self.core.commander, self.cflib, self.core.t
        while stack.notices:
            text = stack.notices.pop(0)
            if text.startswith("Crazyflie link") and self.report is not None:
                self.report(text)
            if text.startswith("Crazyflie link back"):
                cmd._say(4, text)
                if cmd.armed and not cmd.landed and cmd.mode is Px4Mode.LAND:
                    stack.land()  # the landing asked while the radio was gone never arrived
            elif "refused to arm" in text:
                cmd._say(4, f"Arming denied: {text}")
                cmd.disarm(True, "(Crazyflie refused)")
            elif cmd.armed and not cmd.landed and cmd.mode is not Px4Mode.LAND:
                cmd._failsafe(text, Px4Mode.LAND, now)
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
            if self.core.commander.mode is Px4Mode.OFFBOARD and self.core.commander.armed:
                self.core.tick()  # the new target leaves as CRTP now
