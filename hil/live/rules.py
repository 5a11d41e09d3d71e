"""What the robot does with the ankle: the rules of a live session (``--rule``).

A rule turns the pipeline's output into the lab point the guard gets:

- ``mirror``: the robot follows the ankle (the paper's mapping, causal): the
  predicted ankle placed in the lab, with the ankle's predicted velocity in z
  for a controller that uses it (`Mirror`).
- ``reward``: the robot hovers at the origin and answers each detected kick
  with a bob (`hil.live.reward`), as the mobile answers the infant's kicks in
  the mobile paradigm; ``none``: it hovers (a baseline or extinction phase).

``target(now, predicted, filtered, estimate)`` returns the lab point (m) for a
sample (``estimate`` None when the session holds between samples);
``tick(now)`` is called every turn of the loop; ``on_kick(now, kick)`` for
each detected kick (returns a `hil.live.reward.RewardRecord` or None);
``moves_alone`` says the rule moves the robot between samples too (a bob);
``feedforward(now)`` gives the velocity and acceleration of the target at
``now`` when the rule knows them (a bob's profile), else None (position only).
"""

from __future__ import annotations

import enum
from typing import Any

from firmware_model.wire.frames import Vec3
from hil.live.reward import Reward, RewardParams


class RuleName(enum.StrEnum):
    """``--rule`` and a protocol phase's ``rule``."""

    MIRROR = "mirror"
    REWARD = "reward"
    NONE = "none"


class Mirror:
    """Follow the ankle: the predicted ankle, placed, with its predicted velocity on the feedforward axes.

    ``ff_gain`` (x, z): lab m/s per camera-plane m/s of the pipeline's predicted velocity on each axis: the
    placement's scale on an axis that carries feedforward (`hil.live.pipeline.mirror_delay`), 0 on one that
    does not (a zero velocity there is a position-only setpoint to the controller). (0, 0): positions alone.
    """

    moves_alone = False

    def __init__(self, ff_gain: tuple[float, float] = (0.0, 0.0)) -> None:
        self.ff_gain = ff_gain
        self._vel: Vec3 = (0.0, 0.0, 0.0)  # m/s, lab: the last sample's predicted velocity on the ff axes

    def target(self, now: float, predicted: Vec3, filtered: Vec3, estimate: Any) -> Vec3:
        """Return the placed prediction (and keep the sample's predicted velocity for `feedforward`)."""
        v = None if estimate is None else estimate.predicted_velocity
        gx, gz = self.ff_gain
        self._vel = (0.0, 0.0, 0.0) if v is None else (gx * v[0], 0.0, gz * v[1])
        return predicted

    def tick(self, now: float) -> None:
        """Nothing happens between samples."""

    def on_kick(self, now: float, kick: Any) -> None:
        """A kick changes nothing."""

    def feedforward(self, now: float) -> tuple[Vec3, Vec3] | None:
        """Return the last sample's predicted velocity (m/s) and a zero acceleration; None: positions alone."""
        if self.ff_gain == (0.0, 0.0):
            return None
        return self._vel, (0.0, 0.0, 0.0)


class Hover:
    """Hold the origin whatever the ankle does."""

    moves_alone = False

    def __init__(self, origin: Vec3) -> None:
        self.origin = origin

    def target(self, now: float, predicted: Vec3, filtered: Vec3, estimate: Any) -> Vec3:
        """Return the origin."""
        return self.origin

    def tick(self, now: float) -> None:
        """Nothing happens between samples."""

    def on_kick(self, now: float, kick: Any) -> None:
        """A kick changes nothing."""

    def feedforward(self, now: float) -> None:
        """Position only."""


def make_rule(name: RuleName, origin: Vec3, fence_top: float, reward: Any = None,
              mirror_ff: tuple[float, float] = (0.0, 0.0)) -> Any:
    """Return a fresh rule ``name`` hovering at / placed on ``origin`` (``reward``: RewardParams or None;
    ``mirror_ff``: the mirror's ``ff_gain``)."""
    if name is RuleName.MIRROR:
        return Mirror(mirror_ff)
    if name is RuleName.REWARD:
        return Reward(origin, fence_top, reward or RewardParams())
    return Hover(origin)
