"""Autopilot dialects: what differs between flight stacks that all speak MAVLink, behind one neutral interface.

The session, the landing and the pre-flight checks speak of ``FlightMode``
(neutral: HOLD, OFFBOARD, ...) and ask the vehicle's dialect how to reach it.
A dialect says how a mode is encoded (HEARTBEAT.custom_mode, the
MAV_CMD_DO_SET_MODE parameters), how to take off, how long to stream
setpoints before asking for the offboard mode, and how to read the vehicle's
own failsafe. It is chosen from what the vehicle reports: HEARTBEAT.autopilot
(``dialect_for``). PX4 is the one dialect today; a second autopilot is a new
class registered in ``DIALECTS`` (docs/dialects.md sketches ArduPilot's), not
an edit of the session.
"""

from __future__ import annotations

import math

from firmware_model.wire import mavlink, px4
from hil.vehicle.interface import Dialect, FlightMode, Vehicle, VehicleStatus


class Px4Dialect:
    """PX4: custom modes main << 16 | sub << 24, takeoff by MIS_TAKEOFF_ALT + NAV_TAKEOFF, > 1 s pre-stream."""

    name = "PX4"
    prestream_s = 1.2  # s: PX4 refuses OFFBOARD without a stream (docs: "> 2 Hz for > 1 s"), with margin
    _MODES = {
        px4.Px4Mode.POSCTL: FlightMode.POSITION,
        px4.Px4Mode.TAKEOFF: FlightMode.TAKEOFF,
        px4.Px4Mode.HOLD: FlightMode.HOLD,
        px4.Px4Mode.OFFBOARD: FlightMode.OFFBOARD,
        px4.Px4Mode.LAND: FlightMode.LAND,
    }
    _PX4 = {neutral: native for native, neutral in _MODES.items()}

    def mode_of(self, custom_mode: int) -> FlightMode | None:
        native = px4.Px4Mode.from_custom_mode(custom_mode)
        return None if native is None else self._MODES.get(native)  # AUTO.MISSION: no host mode of ours

    def mode_name(self, custom_mode: int) -> str:
        native = px4.Px4Mode.from_custom_mode(custom_mode)
        return native.name if native is not None else f"custom_mode {custom_mode:#x}"

    def set_mode_params(self, mode: FlightMode) -> tuple[float, float, float]:
        main, sub = self._PX4[mode].value
        return (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(int(main)), float(int(sub)))

    def prepare_takeoff(self, vehicle: Vehicle, climb_m: float) -> None:
        # As MAVSDK's action.set_takeoff_altitude: MIS_TAKEOFF_ALT, m above home (where the vehicle stands now).
        # Set before arming: a starved host once took longer from the arm to NAV_TAKEOFF than a 5x vehicle's
        # COM_DISARM_PRFLT (10 s of vehicle time) with a parameter round trip between them.
        vehicle.set_param("MIS_TAKEOFF_ALT", climb_m)

    def takeoff(self, vehicle: Vehicle) -> int:
        # As MAVSDK's action.takeoff: NAV_TAKEOFF with a NaN altitude (PX4 reads a finite param7 as AMSL, which a
        # lab has no use for), to MIS_TAKEOFF_ALT.
        nan = math.nan
        return vehicle.command(mavlink.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, nan, nan, nan, nan), name="takeoff")

    def failsafe(self, status: VehicleStatus, flying: FlightMode) -> str | None:
        if status.mode is flying:
            return None
        return f"the vehicle left {flying.name} on its own (now {self.mode_name(status.custom_mode)}): its failsafe"


DIALECTS: dict[int, Dialect] = {mavlink.MAV_AUTOPILOT_PX4: Px4Dialect()}


def dialect_for(autopilot: int) -> Dialect | None:
    """Return the dialect of HEARTBEAT.autopilot ``autopilot`` (MAV_AUTOPILOT), or None when kickflight has none."""
    return DIALECTS.get(int(autopilot))
