"""Low-level setpoints: generic port 7 and legacy port 3 (crtp_commander_generic.c, crtp_commander_rpyt.c,
crtp_commander.c).

Generic channel 0, first byte the type: stop 0 (the null setpoint: motors off), fullState 6
(int16 mm, mm/s, mm/s^2, a compressed quaternion, int16 mrad/s rates), position 7 (float m, yaw
deg), velocityWorld 8 (float m/s, yaw rate deg/s), hover 10 (body vx, vy m/s, yaw rate deg/s,
absolute z m). Channel 1 meta command notifySetpointsStop 0 (u32 ms, ignored as in the firmware):
commanderRelaxPriority, the high-level commander may fly again. Every low-level setpoint takes
COMMANDER_PRIORITY_CRTP and stops the high-level planner (commanderSetSetpoint).
Legacy port 3 (roll, pitch, yaw deg, u16 thrust): thrust is locked until a zero-thrust packet;
locked or below MIN_THRUST 1000 it is the null setpoint. The emulated controllers fly position
(with velocity/acceleration feedforward) only, so velocity and hover setpoints fly a moving
position target (the carrot, advanced by the commanded velocity every tick, velocity as
feedforward), and the attitude-level setpoints (unlocked RPYT thrust, zDistance, manual, altHold,
CPPM) are not flown: they are counted, announced once on the console, and leave the previous
setpoint (and its watchdog age) in force.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from firmware_model.crtp.packet import PORT_SETPOINT, PORT_SETPOINT_GENERIC, Packet

STOP, FULL_STATE, POSITION, VELOCITY_WORLD, HOVER = 0, 6, 7, 8, 10
META_NOTIFY_SETPOINTS_STOP = 0
MIN_THRUST = 1000
PRIORITY_LOWEST, PRIORITY_CRTP = 1, 2  # commander.h (HIGHLEVEL == LOWEST == 1)


@dataclass(frozen=True)
class Setpoint:
    """A decoded low-level setpoint (lab z up: m, m/s, m/s^2, rad, rad/s); kind 'stop' = motors off."""

    kind: str  # "stop", "position", "full_state", "velocity", "hover"
    stamp: float  # s, vehicle time it arrived
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vel: tuple[float, float, float] = (0.0, 0.0, 0.0)
    acc: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    yaw_rate: float = 0.0
    body_velocity: bool = False  # hover: vel x, y in the body frame


def quat_decompress(comp: int) -> tuple[float, float, float, float]:
    """Return (x, y, z, w) of a quatcompress.h 32-bit quaternion (largest index in the top 2 bits, 3 x 9 bits +
    sign)."""
    mask = (1 << 9) - 1
    i_largest = comp >> 30
    q = [0.0, 0.0, 0.0, 0.0]
    sum_sq = 0.0
    for i in range(3, -1, -1):
        if i != i_largest:
            mag, neg = comp & mask, (comp >> 9) & 1
            comp >>= 10
            q[i] = math.sqrt(0.5) * mag / mask * (-1.0 if neg else 1.0)
            sum_sq += q[i] * q[i]
    q[i_largest] = math.sqrt(max(0.0, 1.0 - sum_sq))
    return q[0], q[1], q[2], q[3]


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class LowLevelCommander:
    """Decodes port 3 / port 7 packets into the current low-level setpoint and the commander priority."""

    def __init__(self) -> None:
        self.setpoint: Setpoint | None = None
        self.priority = PRIORITY_LOWEST
        self.thrust_locked = True
        self.unsupported: dict[str, int] = {}  # kind -> packets not flown
        self.received = 0

    def _take(self, sp: Setpoint) -> None:
        self.setpoint = sp
        self.priority = PRIORITY_CRTP
        self.received += 1

    def handle(self, pk: Packet, t: float) -> str | None:
        """Decode one packet at ``t``; return 'setpoint' (the high-level planner must stop), 'relax', a
        not-flown kind's name the first time it is seen (for a console line), or None."""
        d = pk.data
        if pk.port == PORT_SETPOINT and pk.channel == 0 and len(d) >= 14:
            return self._rpyt(d, t)
        if pk.port != PORT_SETPOINT_GENERIC or not d:
            return None
        if pk.channel == 1:
            if d[0] == META_NOTIFY_SETPOINTS_STOP:
                self.priority = PRIORITY_LOWEST
                return "relax"
            return None
        if pk.channel != 0:
            return None
        sp = self._generic(d[0], d[1:], t)
        if sp is None:
            return self._unsupported(f"generic type {d[0]}")
        self._take(sp)
        return "setpoint"

    def _generic(self, kind: int, body: bytes, t: float) -> Setpoint | None:
        try:
            if kind == STOP:
                return Setpoint("stop", t)
            if kind == POSITION:
                x, y, z, yaw = struct.unpack_from("<ffff", body)
                return Setpoint("position", t, (x, y, z), yaw=math.radians(yaw)) if _finite(x, y, z, yaw) else None
            if kind == VELOCITY_WORLD:
                vx, vy, vz, yr = struct.unpack_from("<ffff", body)
                if not _finite(vx, vy, vz, yr):
                    return None
                return Setpoint("velocity", t, vel=(vx, vy, vz), yaw_rate=math.radians(yr))
            if kind == HOVER:
                vx, vy, yr, z = struct.unpack_from("<ffff", body)
                if not _finite(vx, vy, yr, z):
                    return None
                return Setpoint("hover", t, (0.0, 0.0, z), (vx, vy, 0.0), yaw_rate=math.radians(yr), body_velocity=True)
            if kind == FULL_STATE:
                v = struct.unpack_from("<9hI3h", body)
                q = quat_decompress(v[9])
                return Setpoint("full_state", t, tuple(c / 1000.0 for c in v[0:3]), tuple(c / 1000.0 for c in v[3:6]),
                                tuple(c / 1000.0 for c in v[6:9]), yaw=yaw_of(*q))
        except struct.error:
            return None
        return None

    def _rpyt(self, d: bytes, t: float) -> str | None:
        roll, pitch, yaw, thrust = struct.unpack_from("<fffH", d)
        if self.priority < PRIORITY_LOWEST:  # COMMANDER_PRIORITY_DISABLE never happens here; kept for the rule
            self.thrust_locked = True
        if thrust == 0:
            self.thrust_locked = False
        if self.thrust_locked or thrust < MIN_THRUST:
            self._take(Setpoint("stop", t))
            return "setpoint"
        return self._unsupported("legacy roll/pitch/yaw-rate/thrust")

    def _unsupported(self, kind: str) -> str | None:
        n = self.unsupported.get(kind, 0)
        self.unsupported[kind] = n + 1
        return kind if n == 0 else None
