"""The high-level commander, port 8 (crazyflie-firmware crtp_commander_high_level.c, planner.c, pptraj.c).

Commands (channel 0, first byte): stop 3, start_trajectory 5, define_trajectory 6, takeoff_2 7, land_2 8,
go_to_2 12, start_trajectory_2 13; every command is
answered [command, request bytes 1-2, errno]. Planner rules (planner.c): the planner starts IDLE;
takeoff only from IDLE (else 1), land unless already LANDING (else 1), go_to from any state (from
IDLE or DISABLED it starts at the current estimate, else at the current plan's goal). Takeoff and
land are vertical from the current x, y (and the planner's last yaw) to the given height; a
finished landing goes IDLE, and an IDLE planner asks for the null setpoint: motors off. Every
piece is piecewise_plan_7th_order_no_jerk: a 7th-order polynomial per axis matching position,
velocity, acceleration and zero jerk at both ends (go_to's end: at rest; linear go_to: constant
velocity). Commands for other groups (hlCommander.groupmask) are ignored; while the supervisor is
locked every command but stop answers EBUSY.

Trajectories (crtp_commander_high_level.c define_trajectory, start_trajectory2; planner.c
plan_start_trajectory; pptraj.c piecewise_eval, piecewise_eval_reversed, traj_eval_transform):
``memory`` is the 4096-byte trajectory memory (uploaded through port 4, firmware_model.crtp.memory);
define_trajectory stores a description for ids below 31 (else ENOEXEC), start_trajectory reads the
description's Poly4D pieces (struct poly4d: 4 x 8 float coefficients, x y z yaw, then the duration)
at its offset and flies them from now, stretched by the timescale; ``relative`` shifts them to start
where the planner stands (its last goal, or the estimate when idle), ``relative_yaw`` also turns them
by the shortest angle from the trajectory's start yaw to the planner's, ``reversed`` flies them
backwards (the firmware's reversed evaluation: shifted, never turned). At the end the planner holds
the last point at rest, FLYING and finished. As in the firmware, a start for an id never defined
answers 0 and does nothing. Where the firmware would fly what it finds, the emulator refuses with
EINVAL: pieces beyond the memory, non-finite coefficients, a duration not > 0, a timescale not > 0.
Compressed trajectories (type 1) are not modelled: ENOEXEC.
"""

from __future__ import annotations

import errno
import math
import struct
from dataclasses import dataclass

import numpy as np

from firmware_model.crtp.packet import PORT_SETPOINT_HL, Packet

STOP, START_TRAJECTORY, DEFINE_TRAJECTORY, TAKEOFF_2, LAND_2, GO_TO_2, START_TRAJECTORY_2 = 3, 5, 6, 7, 8, 12, 13
TRAJECTORY_MEMORY_SIZE = 4096  # bytes, crtp_commander_high_level.c
NUM_TRAJECTORY_DEFINITIONS = 31  # crtp_commander_high_level.h
LOCATION_MEM, TYPE_POLY4D = 1, 0  # TRAJECTORY_LOCATION_MEM, CRTP_CHL_TRAJECTORY_TYPE_POLY4D
POLY4D = struct.Struct("<33f")  # struct poly4d: float p[4][8]; float duration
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


GRAV = 9.81  # m/s^2, pptraj.c GRAV


def _yaw_rate(acc: tuple[float, float, float] | list[float], dyaw: float) -> float:
    """Return the planner's omega.z (rad/s): the yaw polynomial's rate times z_body.z (pptraj.c poly4d_eval)."""
    tz = acc[2] + GRAV
    n = math.sqrt(acc[0] * acc[0] + acc[1] * acc[1] + tz * tz)
    return tz / n * dyaw if n > 0.0 else 0.0


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


@dataclass
class Piecewise:
    """A started Poly4D trajectory: pieces stretched by the timescale, and the shift/turn it flies with."""

    pieces: list[tuple[float, list[np.ndarray]]]  # (duration s, [x, y, z, yaw] coefficients), stretched
    t0: float
    reversed: bool = False
    shift: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shift_yaw: float = 0.0
    yaw_rate: float = 0.0  # rad/s, omega.z of the last eval

    @property
    def duration(self) -> float:
        return sum(d for d, _ in self.pieces)

    def eval(self, tau: float) -> tuple[tuple, tuple, tuple, float, bool]:
        """Return (pos, vel, acc, yaw, finished) ``tau`` s after the start."""
        order = reversed(self.pieces) if self.reversed else self.pieces
        for dur, coef in order:
            if tau <= dur:
                u = dur - tau if self.reversed else tau
                ev = [_eval(c, u) for c in coef]
                sign = -1.0 if self.reversed else 1.0
                return self._out(ev, sign, False)
            tau -= dur
        dur, coef = self.pieces[0] if self.reversed else self.pieces[-1]
        ev = [_eval(c, 0.0 if self.reversed else dur) for c in coef]
        return self._out([(e[0], 0.0, 0.0) for e in ev], 1.0, True)

    def _out(self, ev, sign: float, finished: bool):
        pos = [ev[i][0] for i in range(3)]
        vel = [sign * ev[i][1] for i in range(3)]
        acc = [ev[i][2] for i in range(3)]
        yaw = ev[3][0]
        self.yaw_rate = 0.0 if finished else _yaw_rate(acc, sign * ev[3][1])
        if not self.reversed and self.shift_yaw != 0.0:  # traj_eval_transform: turn about z, then shift
            c, s = math.cos(self.shift_yaw), math.sin(self.shift_yaw)
            pos = [c * pos[0] - s * pos[1], s * pos[0] + c * pos[1], pos[2]]
            vel = [c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2]]
            acc = [c * acc[0] - s * acc[1], s * acc[0] + c * acc[1], acc[2]]
            yaw += self.shift_yaw
        pos = [pos[i] + self.shift[i] for i in range(3)]
        return tuple(pos), tuple(vel), tuple(acc), yaw, finished


@dataclass(frozen=True)
class Goal:
    """What the planner asks for at one instant (lab z up; m, m/s, m/s^2, rad)."""

    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float
    yaw_rate: float = 0.0  # rad/s: omega.z, which a goTo from a flying plan starts with (planner.c plan_go_to_from)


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
        self.memory = bytearray(TRAJECTORY_MEMORY_SIZE)  # trajectories_memory
        self.definitions: dict[int, tuple[int, int, int, int]] = {}  # id -> (location, type, offset, n_pieces)
        self.trajectory: Piecewise | None = None  # the trajectory being flown, if any

    # --- planning --------------------------------------------------------------------------
    def _plan(self, t: float, duration: float, start: Goal, end_pos, end_yaw: float, end_vel=(0.0, 0.0, 0.0)) -> None:
        duration = max(float(duration), 1e-3)
        goal_yaw = _wrap(start.yaw) + _wrap(_wrap(end_yaw) - _wrap(start.yaw))
        self._coef = [_poly7(duration, (start.pos[i], start.vel[i], start.acc[i]), (end_pos[i], end_vel[i], 0.0))
                      for i in range(3)]
        if end_vel == (0.0, 0.0, 0.0):  # from the current goal's yaw rate to rest (0 from takeoff, land, idle)
            omz0, omz1 = start.yaw_rate, 0.0
        else:  # linear: a constant yaw rate
            omz0 = omz1 = (goal_yaw - _wrap(start.yaw)) / duration
        self._coef.append(_poly7(duration, (_wrap(start.yaw), omz0, 0.0), (goal_yaw, omz1, 0.0)))
        self._t0, self._T = t, duration
        self.finished = False
        self.trajectory = None

    def goal(self, t: float) -> Goal | None:
        """Return the planned goal at ``t`` (s), or None when IDLE (null setpoint: motors off)."""
        if self.state == IDLE:
            return None
        if self.trajectory is not None:
            pos, vel, acc, yaw, self.finished = self.trajectory.eval(t - self.trajectory.t0)
            self.last_goal = Goal(pos, vel, acc, yaw, self.trajectory.yaw_rate)
            return self.last_goal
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
        acc = (ev[0][2], ev[1][2], ev[2][2])
        g = Goal((ev[0][0], ev[1][0], ev[2][0]), (ev[0][1], ev[1][1], ev[2][1]), acc, ev[3][0],
                 _yaw_rate(acc, ev[3][1]))
        self.last_goal = g
        return g

    def stop(self) -> None:
        """plan_stop: IDLE (a low-level setpoint does this too: commanderSetSetpoint)."""
        self.state = IDLE
        self.trajectory = None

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
            if cmd == DEFINE_TRAJECTORY:
                ident, location, kind, offset, n_pieces = struct.unpack_from("<BBBIB", d, 1)
                if ident >= NUM_TRAJECTORY_DEFINITIONS:
                    return errno.ENOEXEC
                self.definitions[ident] = (location, kind, offset, n_pieces)
                return 0
            if cmd not in (TAKEOFF_2, LAND_2, GO_TO_2, START_TRAJECTORY, START_TRAJECTORY_2):
                return errno.ENOEXEC
            if self.blocked:
                return errno.EBUSY
            if cmd == START_TRAJECTORY:
                group, relative, rev, ident, timescale = struct.unpack_from("<BBBBf", d, 1)
                return self._start(t, cur, group, bool(relative), False, bool(rev), ident, timescale)
            if cmd == START_TRAJECTORY_2:
                group, relative, rel_yaw, rev, ident, timescale = struct.unpack_from("<BBBBBf", d, 1)
                return self._start(t, cur, group, bool(relative), bool(rel_yaw), bool(rev), ident, timescale)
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

    def _start(self, t: float, cur: Goal, group: int, relative: bool, relative_yaw: bool, rev: bool, ident: int,
               timescale: float) -> int:
        if not self._in_group(group) or ident >= NUM_TRAJECTORY_DEFINITIONS or ident not in self.definitions:
            return 0
        location, kind, offset, n = self.definitions[ident]
        if location != LOCATION_MEM:
            return 0
        if kind != TYPE_POLY4D:
            return errno.ENOEXEC  # compressed trajectories are not modelled
        if not (math.isfinite(timescale) and timescale > 0.0) or n == 0 or offset + n * POLY4D.size > len(self.memory):
            return errno.EINVAL
        pieces = []
        stretch = np.array([timescale ** -k for k in range(8)])  # poly4d_stretchtime
        for i in range(n):
            v = POLY4D.unpack_from(self.memory, offset + i * POLY4D.size)
            if not all(math.isfinite(c) for c in v) or v[32] <= 0.0:
                return errno.EINVAL
            pieces.append((v[32] * timescale, [np.array(v[8 * j:8 * j + 8]) * stretch for j in range(4)]))
        traj = Piecewise(pieces, t, rev)
        here = cur if self.state == IDLE or self.last_goal is None else self.last_goal
        if relative:
            start = traj.eval(0.0)
            traj.shift = (here.pos[0] - start[0][0], here.pos[1] - start[0][1], here.pos[2] - start[0][2])
            if relative_yaw:
                traj.shift_yaw = _wrap(_wrap(here.yaw) - _wrap(start[3]))  # shortest_signed_angle_radians
        self.trajectory = traj
        self.state = FLYING
        self.finished = False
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
