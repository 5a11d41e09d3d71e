"""The one setpoint pipeline of simulate, campaign and fly: trajectory -> (smooth) -> place -> guard.

``build_plan`` gives the placed setpoints to replay and the reference they are
scored against; ``guarded_path`` passes a whole plan through the guard (the
in-process runs: `hil simulate`, each run of `hil campaign`), while
`hil fly`'s session passes it point by point through the same guard as it
streams. So a flight and its in-process simulation fly and score the same path:

- position: the placed raw ankle positions (as the paper sent them);
- feedforward (``--feedforward``): the feasible reference (`safety.feasible`)
  through the inverse of the vehicle's identified response (`hil.replay.tracking`,
  `hil.replay.delay`): setpoints that anticipate the vehicle's delay, with velocity
  and acceleration for controllers that use them (mellinger, lee);
- learned (``--correction``): feedforward plus a `hil learn` correction.

The reference of flight.csv is always the placed ankle path before any shaping.

`fence_problem` says whether a plan asks for a setpoint outside the fence minus
its margin: simulate and fly refuse such a plan before anything runs (exit 3),
fly's takeoff target (the first setpoint) included; the guard would otherwise
clamp those setpoints to a face for the whole run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hil.replay.tracking import command, emulator_model, feasible_limits
from safety.feasible import feasible_reference
from safety.guard import Guard
from safety.placement import place

if TYPE_CHECKING:
    from hil.replay.delay import ResponseModel
    from safety.feasible import FeasiblePath
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory

import enum
from dataclasses import dataclass

import numpy as np

from firmware_model.wire.frames import Vec3


class RunMode(enum.StrEnum):
    """What each setpoint carries (metrics.json ``mode``)."""

    POSITION = "position"  # the placed ankle position only
    FEEDFORWARD = "feedforward"  # the feasible reference through the inverse response, with velocity/acceleration
    LEARNED = "learned"  # feedforward plus a `hil learn` correction

    @classmethod
    def of(cls, feedforward: bool) -> "RunMode":
        """Return the mode of a run with or without ``--feedforward``."""
        return cls.FEEDFORWARD if feedforward else cls.POSITION


@dataclass(frozen=True, eq=False)
class Plan:
    """The placed path to replay (lab frame, z up)."""

    t: np.ndarray  # (N,) s, from 0
    pos: np.ndarray  # (N, 3) m: requested setpoints, before the guard
    vel: np.ndarray | None  # (N, 3) m/s feedforward, or None (position only)
    acc: np.ndarray | None  # (N, 3) m/s^2 feedforward, or None
    ref: np.ndarray  # (N, 3) m: what flight.csv scores against
    fps: float  # setpoints per second of the source video
    mode: RunMode = RunMode.POSITION  # metrics.json "mode"
    feasible: FeasiblePath | None = None  # the feasible path the setpoints are built from (None: position mode)
    model: ResponseModel | None = None  # the response model inverted for the setpoints (None: position mode)

    @property
    def n(self) -> int:
        """Number of setpoints."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last setpoint."""
        return float(self.t[-1] - self.t[0])

    @property
    def start(self) -> Vec3:
        """The first setpoint (m): where the vehicle goes before the replay."""
        return (float(self.pos[0, 0]), float(self.pos[0, 1]), float(self.pos[0, 2]))

    @property
    def last(self) -> Vec3:
        """The last setpoint (m): held after the replay."""
        return (float(self.pos[-1, 0]), float(self.pos[-1, 1]), float(self.pos[-1, 2]))

    @property
    def feedforward(self) -> bool:
        """True when setpoints carry velocity and acceleration."""
        return self.vel is not None and self.acc is not None


def fence_problem(plan: Plan, profile: Any, source: str = "") -> str | None:
    """Return why ``plan`` asks for a setpoint outside ``profile``'s fence minus its margin (the first), or None.

    ``source`` names what moved the setpoints there (a correction file), for the message.
    """
    lo = np.asarray(profile.fence.inner_min)
    hi = np.asarray(profile.fence.inner_max)
    pos = np.asarray(plan.pos, dtype=np.float64)
    bad = ~np.isfinite(pos).all(axis=1) | ((pos < lo) | (pos > hi)).any(axis=1)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    p = pos[k]
    what = "the takeoff target (setpoint 1)" if k == 0 else f"setpoint {k + 1} (t = {float(plan.t[k]):.2f} s)"
    by = f" with {source}" if source else ""
    return (f"{what}{by} is at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, outside the fence minus its margin "
            f"({lo[0]:g}..{hi[0]:g}, {lo[1]:g}..{hi[1]:g}, {lo[2]:g}..{hi[2]:g} m); {int(bad.sum())} of "
            f"{plan.n} setpoints are")


def guarded_path(plan: Plan, profile: Any) -> Any:
    """Return ``safety.guard.Guard(profile).apply_path`` of the plan (a ``GuardedPath``: t, pos, vel, acc, stats)."""

    return Guard(profile).apply_path(plan.t, plan.pos, plan.vel, plan.acc)


def build_plan(traj: Trajectory, profile: LabProfile, feedforward: bool, controller: str = "pid",
               correction: np.ndarray | None = None,
               model: ResponseModel | None = None) -> Plan:
    """Return the Plan of ``traj`` placed by ``profile`` for ``controller``.

    ``feedforward``: anticipate through the identified response (``model``, e.g.
    `hil.batch.learn.identify_run` of a real vehicle; default: the emulator's, identified
    once per process); ``correction``: (N, 3) m learned deltas (learned mode).
    """
    placed = place(traj, profile)
    t = placed.t - float(placed.t[0])
    fps = float(traj.fps)
    if not feedforward and correction is None:
        return Plan(t=t, pos=placed.pos, vel=None, acc=None, ref=placed.pos, fps=fps)

    fp = feasible_reference(t, placed.pos, profile, feasible_limits(profile))
    if model is None:
        model = emulator_model(profile, controller, fps)
    cmd = command(t, fp.pos, model, correction=correction)
    return Plan(t=t, pos=cmd.pos, vel=cmd.vel, acc=cmd.acc, ref=placed.pos, fps=fps,
                mode=RunMode.FEEDFORWARD if correction is None else RunMode.LEARNED, feasible=fp, model=model)
