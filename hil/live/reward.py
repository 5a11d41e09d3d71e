"""The reward rule: the robot hovers at the origin and answers each detected kick with a bob.

A bob is a rise to height h, a hold, and the mirrored fall, over
``duration_s``. Rise and fall are the fastest the guard lets through
unchanged: ``accel_mps2`` (below the default profile's 8 m/s^2, leaving room
for the jitter of the setpoint clock), capped at ``speed_mps``, zero velocity
at both ends and at the top. The first setpoint already carries
``lead_s`` of the rise, so the kick's own sample moves the robot. The
smooth sin^2 bob this replaces left the in-process mellinger 5 mm up 8
frames after the gentlest kick's setpoint; this one within 6, reaching 80 %
of the gentlest bob (tests/test_live_reward.py). Its height follows the kick's
vigour (the ankle's speed at detection), as conjugate reinforcement makes
the mobile's motion follow the infant's kicking (Rovee & Rovee 1969,
"Conjugate reinforcement of infant exploratory behavior", J. Exp. Child
Psychol. 8, 33-39). Before a bob starts its top is checked against the
fence minus its margin: a bob that would not fit is lowered to fit, and one
with no room at all is not flown (rewards.csv says which). A kick during a
bob is recorded and not flown: the bob in progress is its answer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from firmware_model.wire.frames import Vec3
from hil.live.kicks import Kick
from trajectories.errors import InputError


@dataclass(frozen=True)
class RewardParams:
    """The bob's shape and how its height follows the kick."""

    duration_s: float = 0.8  # s, one rise and fall
    min_height_m: float = 0.05  # m, the bob of the gentlest kick
    max_height_m: float = 0.2  # m, the bob of the most vigorous (rises in 0.37 s at 6 m/s^2, capped at 0.9 m/s)
    m_per_mps: float = 0.3  # m of height per m/s of ankle speed at detection, above the minimum (0.1-0.4 m/s: 8-17 cm)
    accel_mps2: float = 6.0  # m/s^2 of rise and fall: 3/4 of the default profile's max_accel (the guard's limit)
    speed_mps: float = 0.9  # m/s, fastest rise: below the default profile's max_speed 1.0
    lead_s: float = 1.0 / 30.0  # s of the rise the first setpoint already carries (one video frame)

    def __post_init__(self) -> None:
        for name, lo, hi in (("duration_s", 0.1, 10.0), ("min_height_m", 0.0, 2.0), ("max_height_m", 0.0, 2.0),
                             ("m_per_mps", 0.0, 10.0), ("accel_mps2", 0.1, 100.0), ("speed_mps", 0.01, 10.0),
                             ("lead_s", 0.0, 0.5)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise InputError(f"[reward] {name} = {v!r}: must be within {lo:g}..{hi:g}")
        if self.min_height_m > self.max_height_m:
            raise InputError("[reward] min_height_m: must not exceed max_height_m")
        if 2.0 * self.rise_s(self.max_height_m) > self.duration_s:
            raise InputError(f"[reward] duration_s = {self.duration_s!r}: too short to rise to max_height_m and back "
                             f"at accel_mps2 and speed_mps (needs {2.0 * self.rise_s(self.max_height_m):.3f} s)")

    def height(self, kick: Kick) -> float:
        """Return the bob height (m) a kick earns."""
        return min(self.min_height_m + self.m_per_mps * kick.speed, self.max_height_m)

    def rise_s(self, h: float) -> float:
        """Return the seconds the rise to ``h`` m takes (accelerate, cruise at the speed cap, brake)."""
        if h <= 0.0:
            return 0.0
        a = self.accel_mps2
        ta = min(math.sqrt(h / a), self.speed_mps / a)
        return 2.0 * ta + (h - a * ta * ta) / (a * ta)

    def rise(self, s: float, h: float) -> float:
        """Return the height (m) ``s`` s into the accel- and speed-limited rise to ``h`` m (h after the rise)."""
        return self.rise_motion(s, h)[0]

    def rise_motion(self, s: float, h: float) -> tuple[float, float, float]:
        """Return height (m), vertical speed (m/s) and acceleration (m/s^2) ``s`` s into the rise to ``h`` m."""
        if h <= 0.0 or s <= 0.0:
            return 0.0, 0.0, 0.0
        a = self.accel_mps2
        ta = min(math.sqrt(h / a), self.speed_mps / a)  # s accelerating (then as long braking)
        v = a * ta  # m/s, top speed
        cruise = (h - a * ta * ta) / v  # s at the top speed (0 when the speed cap is not reached)
        if s < ta:
            return 0.5 * a * s * s, a * s, a
        if s < ta + cruise:
            return 0.5 * a * ta * ta + v * (s - ta), v, 0.0
        left = 2.0 * ta + cruise - s
        return (h, 0.0, 0.0) if left <= 0.0 else (h - 0.5 * a * left * left, a * left, -a)

    def offset(self, s: float, h: float) -> float:
        """Return the bob's height (m) above the origin ``s`` s after it started (0 outside it)."""
        return self.motion(s, h)[0]

    def motion(self, s: float, h: float) -> tuple[float, float, float]:
        """Return the bob's height (m), vertical speed (m/s) and acceleration (m/s^2) ``s`` s after it started
        (the fall mirrors the rise: its speed is the rise's negated, its acceleration the same)."""
        if s < 0.0 or s >= self.duration_s:
            return 0.0, 0.0, 0.0
        fall = s > self.duration_s - s
        z, vz, az = self.rise_motion(self.duration_s - s if fall else s, h)
        return z, (-vz if fall else vz), az


@dataclass(frozen=True)
class RewardRecord:
    """One kick the reward rule saw: rewards.csv."""

    kick_detected_s: float  # s, the kick's detection (source capture clock)
    t_start: float  # s, session time the bob started (or would have)
    height_m: float  # m, flown (0 when not flown)
    asked_m: float  # m, what the kick earned before the fence check
    outcome: str  # "flown" | "lowered" (fence) | "no room" (fence) | "during reward"


class Reward:
    """Hover at ``origin``; a kick starts a bob (``on_kick``); ``target`` is the bob's point at session time."""

    moves_alone = True

    def __init__(self, origin: Vec3, fence_top: float, params: RewardParams = RewardParams()) -> None:
        self.origin = origin
        self.fence_top = fence_top  # m, highest z the fence minus its margin allows
        self.params = params
        self.records: list[RewardRecord] = []
        self._bob: tuple[float, float] | None = None  # (session s start, height m)

    def on_kick(self, now: float, kick: Kick) -> RewardRecord:
        """Start the bob ``kick`` earns (fence-checked first); return its record."""
        asked = self.params.height(kick)
        if self.bobbing(now):
            rec = RewardRecord(kick.detected_s, now, 0.0, asked, "during reward")
        else:
            room = self.fence_top - self.origin[2]
            h = min(asked, room)
            if h <= 0.0:
                rec = RewardRecord(kick.detected_s, now, 0.0, asked, "no room")
            else:
                self._bob = (now - self.params.lead_s, h)
                rec = RewardRecord(kick.detected_s, now, h, asked, "flown" if h == asked else "lowered")
        self.records.append(rec)
        return rec

    def bobbing(self, now: float) -> bool:
        """True while a bob is in progress."""
        return self._bob is not None and now - self._bob[0] < self.params.duration_s

    def target(self, now: float, predicted: Vec3, filtered: Vec3, estimate: Any) -> Vec3:
        """Return the bob's point at ``now`` (the origin when none runs)."""
        if not self.bobbing(now):
            return self.origin
        assert self._bob is not None  # bobbing() holds only with a bob
        t0, h = self._bob
        o = self.origin
        return (o[0], o[1], o[2] + self.params.offset(now - t0, h))

    def feedforward(self, now: float) -> tuple[Vec3, Vec3] | None:
        """Return the bob's velocity (m/s) and acceleration (m/s^2) at ``now`` (zero when none runs): sent with
        its point, the vehicle starts up with the bob instead of one controller lag behind it."""
        if not self.bobbing(now):
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        assert self._bob is not None  # bobbing() holds only with a bob
        t0, h = self._bob
        _, vz, az = self.params.motion(now - t0, h)
        return (0.0, 0.0, vz), (0.0, 0.0, az)

    def tick(self, now: float) -> None:
        """Forget a finished bob."""
        if self._bob is not None and not self.bobbing(now):
            self._bob = None
