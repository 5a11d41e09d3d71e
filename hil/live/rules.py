"""What the robot does with the ankle: the rules of a live session (``--rule``).

A rule turns the pipeline's output into the lab point the guard gets:

- ``mirror``: the robot follows the ankle (the paper's mapping, causal): the
  predicted ankle placed in the lab, with the ankle's predicted velocity and
  (bounded) acceleration in z for a controller that uses them (`Mirror`).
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


# m/s^2, bound per controller on the mirror's acceleration feedforward; within 1 the thrust stays within 10 % of
# the hover's. Unbounded, a vigorous z stroke asked for up to 8 m/s^2 down, the thrust nearly vanished and
# mellinger lost x (S5-T2 x MSE 0.65 -> 10e-3 m^2). Chosen on the tuning half of the trials
# (bench_live.MIRROR_TUNE): mellinger gained 1.56x without acceleration, 1.22x unbounded, 1.40x within 3, 1.60x
# within 2, 1.68x within 1, 1.60x within 0.5; lee 1.22x without, 1.31x within 0.3, 1.27x within 0.6, 1.17x
# within 1. pid ignores it.
MIRROR_ACCEL_MPS2 = {"mellinger": 1.0, "lee": 0.3}


class Mirror:
    """Follow the ankle: the predicted ankle, placed, with its predicted velocity and acceleration on the
    feedforward axes.

    ``ff_gain`` (x, z): lab m/s per camera-plane m/s of the pipeline's predicted velocity (and m/s^2 per
    m/s^2 of its acceleration, bounded by ``accel_limit`` m/s^2, the controller's MIRROR_ACCEL_MPS2) on each
    axis: the placement's scale on an axis that carries feedforward (`hil.live.pipeline.mirror_delay`), 0 on
    one that does not (a zero velocity and acceleration there is a position-only setpoint to the controller).
    (0, 0): positions alone.
    """

    moves_alone = False

    def __init__(self, ff_gain: tuple[float, float] = (0.0, 0.0), accel_limit: float = 0.0) -> None:
        self.ff_gain = ff_gain
        self.accel_limit = accel_limit
        self._ff: tuple[Vec3, Vec3] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # m/s, m/s^2, lab: the last sample's

    def target(self, now: float, predicted: Vec3, filtered: Vec3, estimate: Any) -> Vec3:
        """Return the placed prediction (and keep the sample's predicted velocity and acceleration)."""
        v = None if estimate is None else estimate.predicted_velocity
        a = None if estimate is None else estimate.predicted_acceleration
        gx, gz = self.ff_gain
        lim = self.accel_limit
        vel = (0.0, 0.0, 0.0) if v is None else (gx * v[0], 0.0, gz * v[1])
        acc = (0.0, 0.0, 0.0) if a is None else (min(max(gx * a[0], -lim), lim), 0.0, min(max(gz * a[1], -lim), lim))
        self._ff = (vel, acc)
        return predicted

    def tick(self, now: float) -> None:
        """Nothing happens between samples."""

    def on_kick(self, now: float, kick: Any) -> None:
        """A kick changes nothing."""

    def feedforward(self, now: float) -> tuple[Vec3, Vec3] | None:
        """Return the last sample's predicted velocity (m/s) and acceleration (m/s^2); None: positions alone."""
        if self.ff_gain == (0.0, 0.0):
            return None
        return self._ff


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
              mirror_ff: tuple[float, float] = (0.0, 0.0), mirror_accel: float = 0.0) -> Any:
    """Return a fresh rule ``name`` hovering at / placed on ``origin`` (``reward``: RewardParams or None;
    ``mirror_ff``, ``mirror_accel``: the mirror's ``ff_gain`` and ``accel_limit``)."""
    if name is RuleName.MIRROR:
        return Mirror(mirror_ff, mirror_accel)
    if name is RuleName.REWARD:
        return Reward(origin, fence_top, reward or RewardParams())
    return Hover(origin)
