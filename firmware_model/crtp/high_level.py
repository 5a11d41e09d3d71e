"""The high-level commander, port 8 (crazyflie-firmware crtp_commander_high_level.c, planner.c, pptraj.c).

Commands (channel 0, first byte): stop 3, takeoff_2 7, land_2 8, go_to_2 12; every command is
answered [command, request bytes 1-2, errno]. Planner rules (planner.c): the planner starts IDLE;
takeoff only from IDLE (else 1), land unless already LANDING (else 1), go_to from any state (from
IDLE or DISABLED it starts at the current estimate, else at the current plan's goal). Takeoff and
land are vertical from the current x, y (and the planner's last yaw) to the given height; a
finished landing goes IDLE, and an IDLE planner asks for the null setpoint: motors off. Every
piece is piecewise_plan_7th_order_no_jerk: a 7th-order polynomial per axis matching position,
velocity, acceleration and zero jerk at both ends (go_to's end: at rest; linear go_to: constant
velocity). Commands for other groups (hlCommander.groupmask) are ignored; while the supervisor is
locked every command but stop answers EBUSY. Define/start trajectory (6, 13) need the
trajectory memory, which the emulator does not have: ENOEXEC.
"""

from __future__ import annotations

import errno
import math
import struct
from dataclasses import dataclass

import numpy as np

from firmware_model.crtp.packet import PORT_SETPOINT_HL, Packet

STOP, TAKEOFF_2, LAND_2, GO_TO_2 = 3, 7, 8, 12
IDLE, FLYING, LANDING = "idle", "flying", "landing"  # TRAJECTORY_STATE_* (DISABLED is never entered here)


def _poly7(duration: float, b0: tuple[float, float, float], b1: tuple[float, float, float]) -> np.ndarray:
    """Return the 8 coefficients (ascending powers of t) of p with p, p', p'' = b0 at 0 and b1 at T, p''' = 0 at
    both."""
    T = duration
    rows = []
    for t in (0.0, T):
        for d in range(4):  # derivative order
            rows.append([math.perm(k, d) * t ** (k - d) if k >= d else 0.0 for k in range(8)])
    rhs = [b0[0], b0[1], b0[2], 0.0, b1[0], b1[1], b1[2], 0.0]
    return np.linalg.solve(np.array(rows), np.array(rhs))


def _eval(c: np.ndarray, t: float) -> tuple[float, float, float]:
    p = v = a = 0.0
    for k in range(7, -1, -1):  # Horner, with the first two derivatives alongside
        a = a * t + 2.0 * v
        v = v * t + p
        p = p * t + float(c[k])
    return p, v, a


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@dataclass(frozen=True)
class Goal:
    """What the planner asks for at one instant (lab z up; m, m/s, m/s^2, rad)."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float


class HighLevelCommander:
    """The planner and the command handler."""

    def __init__(self) -> None:
        self.state = IDLE
        self.group_mask = 0  # hlCommander.groupmask
        self._t0 = 0.0
        self._T = 0.0
        self._coef: list[np.ndarray] = []  # x, y, z, yaw
        self.blocked = False  # set while the supervisor is locked
        self.last_goal: Goal | None = None
        self.finished = True  # crtpCommanderHighLevelIsTrajectoryFinished

    # --- planning --------------------------------------------------------------------------
    def _plan(self, t: float, duration: float, start: Goal, end_pos, end_yaw: float, end_vel=(0.0, 0.0, 0.0)) -> None:
        duration = max(float(duration), 1e-3)
        goal_yaw = _wrap(start.yaw) + _wrap(_wrap(end_yaw) - _wrap(start.yaw))
        self._coef = [_poly7(duration, (start.pos[i], start.vel[i], start.acc[i]), (end_pos[i], end_vel[i], 0.0))
                      for i in range(3)]
        omz = 0.0 if end_vel == (0.0, 0.0, 0.0) else (goal_yaw - _wrap(start.yaw)) / duration
        self._coef.append(_poly7(duration, (_wrap(start.yaw), omz, 0.0), (goal_yaw, omz, 0.0)))
        self._t0, self._T = t, duration
        self.finished = False

    def goal(self, t: float) -> Goal | None:
        """Return the planned goal at ``t`` (s), or None when IDLE (null setpoint: motors off)."""
        if self.state == IDLE:
            return None
        tau = t - self._t0
        if tau >= self._T:
            self.finished = True
            if self.state == LANDING:
                self.state = IDLE
                return None
            tau = self._T
        ev = [_eval(c, tau) for c in self._coef]
        if tau >= self._T:
            ev = [(e[0], 0.0, 0.0) for e in ev]
        g = Goal((ev[0][0], ev[1][0], ev[2][0]), (ev[0][1], ev[1][1], ev[2][1]), (ev[0][2], ev[1][2], ev[2][2]),
                 ev[3][0])
        self.last_goal = g
        return g

    def stop(self) -> None:
        """plan_stop: IDLE (a low-level setpoint does this too: commanderSetSetpoint)."""
        self.state = IDLE

    # --- commands --------------------------------------------------------------------------
    def handle(self, pk: Packet, t: float, current: Goal) -> list[Packet]:
        """Handle one port-8 packet at ``t``; ``current`` is the estimate as a Goal (at rest if not flying)."""
        d = pk.data
        if pk.channel != 0 or not d:
            return []
        ret = self._command(d, t, current)
        head = (d + b"\0\0\0")[:3]
        return [Packet(PORT_SETPOINT_HL, 0, head + bytes((ret,)))]

    def _in_group(self, g: int) -> bool:
        return g == 0 or (g & self.group_mask) != 0

    def _command(self, d: bytes, t: float, cur: Goal) -> int:
        cmd = d[0]
        try:
            if cmd == STOP:
                if self._in_group(d[1]):
                    self.stop()
                return 0
            if cmd not in (TAKEOFF_2, LAND_2, GO_TO_2):
                return errno.ENOEXEC
            if self.blocked:
                return errno.EBUSY
            if cmd in (TAKEOFF_2, LAND_2):
                group, height, yaw, use_current, duration = struct.unpack_from("<Bff?f", d, 1)
                return self._vertical(cmd, t, cur, group, height, yaw, use_current, duration)
            group, relative, linear, x, y, z, yaw, duration = struct.unpack_from("<BBBfffff", d, 1)
        except struct.error:
            return errno.EINVAL
        if not all(math.isfinite(v) for v in (x, y, z, yaw, duration)) or duration <= 0.0:
            return errno.EINVAL
        if not self._in_group(group):
            return 0
        start = cur if self.state == IDLE else (self.goal(t) or cur)
        end = (x + start.pos[0], y + start.pos[1], z + start.pos[2]) if relative else (x, y, z)
        end_yaw = yaw + start.yaw if relative else yaw
        if linear:
            vel = tuple((end[i] - start.pos[i]) / duration for i in range(3))
            start = Goal(start.pos, vel, (0.0, 0.0, 0.0), start.yaw)
            self._plan(t, duration, start, end, end_yaw, end_vel=vel)
        else:
            self._plan(t, duration, start, end, end_yaw)
        self.state = FLYING
        return 0

    def _vertical(self, cmd: int, t: float, cur: Goal, group: int, height: float, yaw: float,
                  use_current: bool, duration: float) -> int:
        if not (math.isfinite(height) and math.isfinite(yaw) and math.isfinite(duration)) or duration <= 0.0:
            return errno.EINVAL
        if not self._in_group(group):
            return 0
        if cmd == TAKEOFF_2 and self.state != IDLE:
            return 1
        if cmd == LAND_2 and self.state == LANDING:
            return 1
        # the planner starts from the last setpoint it gave while flying, from the estimate otherwise
        base = cur if self.state == IDLE or self.last_goal is None else self.last_goal
        start = Goal(base.pos, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), base.yaw)
        self._plan(t, duration, start, (base.pos[0], base.pos[1], height), base.yaw if use_current else yaw)
        self.state = FLYING if cmd == TAKEOFF_2 else LANDING
        return 0
