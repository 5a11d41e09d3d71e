"""The vehicle as the session sees it: a typed ``Vehicle`` protocol and the ``VehicleStatus`` it reports.

``hil.session.session.Session``, ``hil.session.landing.Landing`` and ``hil.session.preflight`` speak
only to this protocol and to the vehicle's ``hil.vehicle.dialect.Dialect``, never to
MAVLink message fields or an autopilot's mode numbers. Today's implementation
is ``hil.vehicle.client.MavlinkClient`` (any MAVLink vehicle; the dialect
chosen from its HEARTBEAT.autopilot). Results are MAV_RESULT numbers
(``firmware_model.wire.mavlink.MavResult``); positions are z-up lab frame.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

if TYPE_CHECKING:
    from firmware_model.wire.mavlink import MavMessage

from firmware_model.wire.frames import Vec3


class FlightMode(enum.Enum):
    """The autopilot-neutral modes kickflight uses (as MAVSDK's ``FlightMode``)."""

    POSITION = "position"  # pilot position hold (PX4 POSCTL, ArduPilot LOITER)
    TAKEOFF = "takeoff"  # climbing to the takeoff altitude
    HOLD = "hold"  # hover where it is (PX4 AUTO.LOITER, ArduPilot GUIDED with no target / BRAKE)
    OFFBOARD = "offboard"  # following the host's setpoint stream (PX4 OFFBOARD, ArduPilot GUIDED)
    LAND = "land"


class Dialect(Protocol):
    """One autopilot's conventions (see the module docstring)."""

    name: str  # for messages: "PX4"
    prestream_s: float  # s of setpoints streamed before asking for OFFBOARD

    def mode_of(self, custom_mode: int) -> FlightMode | None:
        """Return the neutral mode a HEARTBEAT.custom_mode encodes, or None if it is none of ours."""

    def mode_name(self, custom_mode: int) -> str:
        """Return the autopilot's own name of a HEARTBEAT.custom_mode (for messages)."""

    def set_mode_params(self, mode: FlightMode) -> tuple[float, float, float]:
        """Return MAV_CMD_DO_SET_MODE's param1..3 for ``mode``."""

    def prepare_takeoff(self, vehicle: "Vehicle", climb_m: float) -> None:
        """Set what a takeoff climbing ``climb_m`` above where the vehicle stands needs, before arming (so the
        takeoff follows the arm in one command, well inside a preflight auto-disarm such as COM_DISARM_PRFLT)."""

    def takeoff(self, vehicle: "Vehicle") -> int:
        """Start the takeoff ``prepare_takeoff`` set up; return the MAV_RESULT."""

    def failsafe(self, status: "VehicleStatus", flying: FlightMode) -> str | None:
        """Return why the vehicle took control itself (it left ``flying``, e.g. OFFBOARD), or None."""



@dataclass(frozen=True)
class VehicleStatus:
    """The latest vehicle state the receive thread has seen; positions already in the z-up lab frame."""

    sysid: int = 0  # the vehicle's system id (0 until the first heartbeat)
    autopilot: int = 0  # HEARTBEAT.autopilot (MAV_AUTOPILOT), what picks the dialect
    heartbeat_wall: float = 0.0  # s, time.monotonic() of the last vehicle HEARTBEAT
    heartbeats: int = 0
    mode: FlightMode | None = None  # neutral mode, through the dialect (None: not one of ours, or no dialect)
    custom_mode: int = 0  # the autopilot's own encoding (for messages only)
    mode_name: str = ""  # the autopilot's own name of the mode (telemetry.csv), else the custom_mode number
    armed: bool = False
    system_status: int = 0  # MAV_STATE
    landed_state: int = 0  # MAV_LANDED_STATE (0 undefined, 1 ground, 2 air, 3 takeoff, 4 landing)
    time_boot_ms: int = -1  # newest vehicle clock reading
    position_wall: float = 0.0  # s, time.monotonic() of the last LOCAL_POSITION_NED
    position_boot_ms: int = -1  # its time_boot_ms
    pos_zup: Vec3 | None = None  # m, lab frame
    vel_zup: Vec3 | None = None  # m/s, lab frame
    quat_zup: tuple[float, float, float, float] | None = None  # (w, x, y, z) from ATTITUDE_QUATERNION
    sensors_present: int = 0  # SYS_STATUS onboard_control_sensors_*
    sensors_enabled: int = 0
    sensors_health: int = 0
    sys_status_wall: float = 0.0


class Pending(Protocol):
    """A command in flight: ``poll()`` returns its MAV_RESULT once answered, None while waiting."""

    def poll(self) -> int | None: ...


class Vehicle(Protocol):
    """What a flight session needs of a vehicle: connect, health, arm, take off, stream, mode, land, telemetry,
    params."""

    url: str  # what --vehicle named (for messages)

    # connect and telemetry
    @property
    def dialect(self) -> Dialect | None:
        """The autopilot's dialect, known from the first heartbeat (None before, or for an unknown autopilot)."""

    def status(self) -> VehicleStatus:
        """Return the latest state (connect: ``heartbeats > 0``; health: ``hil.session.preflight``)."""

    def add_listener(self, fn: Callable[[MavMessage, float], None]) -> None:
        """Call ``fn(message, monotonic_s)`` for everything the vehicle sends (clock sync, recorders)."""

    def statustexts_since(self, t_monotonic: float) -> list[str]:
        """Return the vehicle's texts begun after ``t_monotonic``, oldest first."""

    def reason_since(self, t_monotonic: float) -> str | None:
        """Return the vehicle's latest text since ``t_monotonic`` (briefly waiting for one), else None."""

    def result_name(self, result: int) -> str:
        """Return the name of a MAV_RESULT for messages."""

    # commands
    def arm(self, on: bool = True, force: bool = False) -> int:
        """Arm (or disarm; ``force`` even in the air); return the MAV_RESULT."""

    def disarm_start(self, force: bool = False) -> Pending:
        """Send a disarm now without waiting."""

    def prepare_takeoff(self, climb_m: float) -> None:
        """Before arming: set up a takeoff by the dialect's recipe, climbing ``climb_m`` (m) above where it stands."""

    def takeoff(self) -> int:
        """Take off as ``prepare_takeoff`` set up; return the MAV_RESULT."""

    def set_mode_start(self, mode: FlightMode) -> Pending:
        """Ask for ``mode`` now without waiting (setpoints keep streaming meanwhile)."""

    def set_mode(self, mode: FlightMode) -> int:
        """Ask for ``mode``; return the MAV_RESULT."""

    def land_start(self) -> Pending:
        """Send a land command now without waiting."""

    def land_and_wait(self) -> int:
        """Command a landing; return the MAV_RESULT."""

    def send_setpoint(self, pos: Vec3, vel: Vec3 | None = None, acc: Vec3 | None = None, yaw: float = 0.0,
                      time_boot_ms: int = 0, at: Callable[[], float | None] | None = None,
                      goto_s: float | None = None) -> float | None:
        """Stream one setpoint (m, m/s, m/s^2, rad; z-up lab frame), stamped with the vehicle clock.

        ``goto_s``: a high-level goTo to ``pos`` over that many s instead (a Crazyflie behind the gateway).

        ``at``: a wait returning the frame's deadline (None: stopped); the frame is made ready
        before it and leaves when it returns, and the call returns what it returned."""

    # parameters (and raw commands, for a dialect's recipes)
    def set_param(self, name: str, value: float) -> float:
        """Set a parameter; return the value the vehicle keeps."""

    def command(self, command: int, params: tuple[float, ...] = (), *, name: str | None = None) -> int:
        """Send a MAV_CMD and return its MAV_RESULT."""


# -- Where the measured vehicle position comes from: mocap (``hil.fly.mocap_feed``) or the vehicle's own telemetry.
EXTRAPOLATE_MAX_S = 0.05  # s: a measurement is carried forward with its velocity at most this far


class Measurement(Protocol):
    """A source of the measured vehicle position (mocap or vehicle telemetry)."""

    def latest(self) -> tuple[float, Vec3, Vec3 | None] | None:
        """Return (session time of the sample s, position m, velocity m/s or None), or None if none yet."""


class VehicleMeasurement:
    """The vehicle's own LOCAL_POSITION_NED (already z-up in the client), stamped with its time_boot_ms."""

    def __init__(self, client: Vehicle) -> None:
        self.client = client

    def latest(self) -> tuple[float, Vec3, Vec3 | None] | None:
        s = self.client.status()
        if s.pos_zup is None:
            return None
        return s.position_boot_ms / 1000.0, s.pos_zup, s.vel_zup


def measured_at(source: Measurement, now: float) -> Vec3 | None:
    """Return the position (m) of ``source`` at session time ``now``, extrapolated; None before any sample."""
    got = source.latest()
    if got is None:
        return None
    t_s, p, v = got
    dt = min(max(now - t_s, 0.0), EXTRAPOLATE_MAX_S)
    if v is None or dt == 0.0:
        return p
    return (p[0] + v[0] * dt, p[1] + v[1] * dt, p[2] + v[2] * dt)
