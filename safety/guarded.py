"""The types the safety guard issues: a guarded setpoint, a guarded path, the guard's counts.

Only `safety.guard.Guard` makes these (their constructors raise TypeError);
they live here so the guard's module holds the shaping alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safety.profile import Vec3


@dataclass(frozen=True)
class GuardedSetpoint:
    """A setpoint that passed the safety guard: the only type vehicles accept.

    Made only by `Guard.apply` (or `GuardedPath.setpoint`): calling the
    constructor (or `dataclasses.replace`) raises TypeError, so no code path
    can hand a vehicle an unchecked or edited setpoint by accident. Lab
    frame, z up.
    """

    t: float  # s, the time the setpoint was applied at
    pos: Vec3  # m, inside the fence minus the margin
    vel: Vec3 | None  # m/s feedforward, norm <= max_speed, 0 on fence-clamped axes; None = none
    acc: Vec3 | None  # m/s^2 feedforward, norm <= max_accel, 0 on fence-clamped axes; None = none
    yaw: float  # rad, z-up yaw (from x towards y)
    clamped: bool  # True when the guard changed anything of this setpoint

    def __post_init__(self) -> None:
        raise TypeError("GuardedSetpoint is made only by safety.guard.Guard (use Guard(profile).apply)")


def _issue(t: float, pos: Vec3, vel: Vec3 | None, acc: Vec3 | None, yaw: float, clamped: bool) -> GuardedSetpoint:
    """Return a GuardedSetpoint without its refusing constructor (this module's privilege)."""
    sp = object.__new__(GuardedSetpoint)
    for name, value in (("t", t), ("pos", pos), ("vel", vel), ("acc", acc), ("yaw", yaw), ("clamped", clamped)):
        object.__setattr__(sp, name, value)
    return sp


@dataclass(frozen=True)
class GuardStats:
    """What a guard changed so far (metrics.json ``safety``)."""

    clamped: int = 0  # setpoints the guard changed (position, velocity or acceleration)
    breaches: int = 0  # setpoints that arrived outside the fence minus the margin
    accel_exceeded: int = 0  # steps where a fence face stopped the setpoint harder than max_accel
    max_shift_m: float = 0.0  # m, largest distance between a requested and a sent position


@dataclass(frozen=True, eq=False)
class GuardedPath:
    """A whole path through the guard: read-only arrays, row k as `Guard.apply` gives it.

    Made only by `Guard.apply_path` (the constructor raises TypeError, as for `GuardedSetpoint`).
    """

    t: np.ndarray  # (N,) s
    pos: np.ndarray  # (N, 3) m
    vel: np.ndarray | None  # (N, 3) m/s, None when no feedforward was given
    acc: np.ndarray | None  # (N, 3) m/s^2, idem
    clamped: np.ndarray  # (N,) bool: row changed by the guard
    breach: np.ndarray  # (N,) bool: row arrived outside the fence minus the margin
    stats: GuardStats  # the guard's totals after this path

    def __post_init__(self) -> None:
        raise TypeError("GuardedPath is made only by safety.guard.Guard (use Guard(profile).apply_path)")

    @property
    def n(self) -> int:
        """Number of setpoints."""
        return int(self.t.shape[0])

    def setpoint(self, k: int, yaw: float = 0.0) -> GuardedSetpoint:
        """Return row ``k`` as the `GuardedSetpoint` a vehicle accepts."""
        vel = None if self.vel is None else _vec3(self.vel[k])
        acc = None if self.acc is None else _vec3(self.acc[k])
        return _issue(float(self.t[k]), _vec3(self.pos[k]), vel, acc, float(yaw), bool(self.clamped[k]))


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


def _vec3(row: np.ndarray) -> tuple[float, float, float]:
    return (float(row[0]), float(row[1]), float(row[2]))
