"""Kick detection on the live ankle stream, causal, and its scoring against the generator's annotations.

The definition follows Thelen & Fisher (1983), "The organization of
spontaneous leg movements in newborn infants", J. Motor Behavior 15(4)
353-377: a kick is a flexion phase followed by an extension phase, a
movement away from the held posture and back. On the ankle alone (no joint
angles) that is an excursion of the ankle from where it was held, counted
when the excursion exceeds an amplitude threshold (as mobile-paradigm
studies count kicks by a displacement criterion, e.g. Kim et al. 2021,
Infancy 26(5) 756-769, a virtual threshold the leg must cross); the
threshold is calibrated on the session's baseline phase, where the infant
kicks spontaneously (`calibrated_amplitude`).

The detector runs on the Kalman filter's output (`hil.live.pipeline`):

- armed at a held posture (the anchor, updated while the ankle is still);
- a movement starts when the ankle's speed exceeds ``onset_speed``; its
  onset is back-dated from that crossing by ``3 d / v`` (a minimum-jerk
  start grows as t^3, so displacement over speed is a third of the time
  since it began);
- the kick is detected as soon as the excursion from the anchor, plus the
  speed away from it times ``lookahead_s``, reaches the amplitude (and the
  excursion itself half of it): a reward can start before the stroke's peak;
- it re-arms when the ankle is back within ``rearm_fraction`` of the peak
  excursion (the extension completing the cycle), or has held a new
  posture for ``hold_s``; while the ankle still comes back (away from the
  kick's far point, maybe past the old posture to a new one) the anchor
  follows it, so the next kick is measured from where the return ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from trajectories.errors import InputError

Vec2 = tuple[float, float]


@dataclass(frozen=True)
class KickParams:
    """The detector's parameters (camera-plane metres, seconds)."""

    amplitude_m: float = 0.015  # m, excursion that makes a movement a kick (replaced by the baseline's calibration)
    onset_speed: float = 0.04  # m/s, a movement starts above this speed (a still ankle's filtered speed is ~0.01)
    lookahead_s: float = 0.1  # s, the excursion is judged this far ahead on the current velocity
    rearm_fraction: float = 0.5  # back within this fraction of the peak excursion from the anchor: re-armed
    hold_s: float = 0.5  # s still at a new posture: re-armed there
    calibration_fraction: float = 0.4  # baseline: amplitude = this x the median excursion of its movements
    min_amplitude_m: float = 0.008  # m, the calibration never goes below (chatter and drift stay under it)

    def __post_init__(self) -> None:
        for name in ("amplitude_m", "onset_speed", "lookahead_s", "rearm_fraction", "hold_s",
                     "calibration_fraction", "min_amplitude_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 10.0):
                raise InputError(f"[kicks] {name} = {v!r}: must be within 0..10")


@dataclass(frozen=True)
class Kick:
    """One detected kick (times on the source's capture clock, s)."""

    onset_s: float  # s, estimated start of the movement
    detected_s: float  # s, capture time of the sample that made it a kick
    peak_s: float  # s, capture time of the largest excursion (final once the kick ends)
    amplitude_m: float  # m, the largest excursion from the held posture
    speed: float  # m/s, the ankle's speed at detection: the vigour a conjugate reward follows


class KickDetector:
    """Feed ``step(t, pos, vel)`` per accepted sample; it returns a Kick when one is detected (else None)."""

    def __init__(self, params: KickParams = KickParams()) -> None:
        self.params = params
        self.amplitude_m = params.amplitude_m
        self.anchor: Vec2 | None = None
        self.armed = True
        self.kicks: list[Kick] = []  # every kick so far, peak and amplitude final once each one ended
        self.excursions: list[float] = []  # m, the peak excursion of every movement (for calibration)
        self._moving_since: float | None = None  # s, estimated onset of the movement in progress
        self._peak = (0.0, 0.0)  # (excursion m, t s) of the movement in progress
        self._peak_pos: Vec2 = (0.0, 0.0)  # m, where that excursion was
        self._still_since: float | None = None
        self._fired = False
        self._returning_from: Vec2 | None = None  # the last kick's far point while the ankle still comes back

    def step(self, t: float, pos: Vec2, vel: Vec2) -> Kick | None:
        """Return the Kick this sample completes the detection of, or None."""
        p = self.params
        speed = math.hypot(vel[0], vel[1])
        if self.anchor is None:
            self.anchor = pos
        exc = math.hypot(pos[0] - self.anchor[0], pos[1] - self.anchor[1])
        if speed < p.onset_speed:
            self._still(t, pos, exc)
            return None
        self._still_since = None
        if self._returning_from is not None:
            r = self._returning_from
            if (pos[0] - r[0]) * vel[0] + (pos[1] - r[1]) * vel[1] > 0.0:
                self.anchor = pos  # still coming back (maybe past the old posture): the anchor follows
                return None
            self._returning_from = None  # turned: a new stroke starts from here
            exc = 0.0
        # speed away from the anchor: a kick moves away from the held posture; coming back is its extension
        radial = ((pos[0] - self.anchor[0]) * vel[0] + (pos[1] - self.anchor[1]) * vel[1]) / exc if exc > 0 else speed
        if self.armed and radial <= 0.0:
            self._moving_since = None  # not (yet) going away: no onset
            return None
        if self._moving_since is None:
            self._moving_since = max(t - 3.0 * exc / speed, t - 0.3)
            self._peak = (exc, t)
        if exc > self._peak[0]:
            self._peak = (exc, t)
            self._peak_pos = pos
        # half the amplitude reached for real: a return stroke passing through the anchor at speed is no kick
        if (self.armed and not self._fired and exc >= 0.5 * self.amplitude_m
                and exc + radial * p.lookahead_s >= self.amplitude_m):
            self._fired = True
            self.armed = False
            kick = Kick(self._moving_since, t, t, exc, speed)
            self.kicks.append(kick)
            return kick
        if not self.armed and self._peak[0] > 0 and exc <= p.rearm_fraction * self._peak[0]:
            self._end_movement()
            self._returning_from = self._peak_pos
        return None

    def _still(self, t: float, pos: Vec2, exc: float) -> None:
        p = self.params
        if self._still_since is None:
            self._still_since = t
        self._returning_from = None
        if self._moving_since is not None and self._fired:
            self._finish_kick()
        if self.armed:
            if self._moving_since is not None:
                self.excursions.append(self._peak[0])
            self._moving_since = None
            self.anchor = pos  # the held posture wanders: follow it while armed and still
        elif exc <= p.rearm_fraction * self._peak[0] or t - self._still_since >= p.hold_s:
            self._end_movement()
            self.anchor = pos

    def _finish_kick(self) -> None:
        """Give the last kick its final peak and amplitude."""
        k = self.kicks[-1]
        if self._peak[0] > k.amplitude_m:
            self.kicks[-1] = Kick(k.onset_s, k.detected_s, self._peak[1], self._peak[0], k.speed)

    def _end_movement(self) -> None:
        if self._fired:
            self._finish_kick()
        self.excursions.append(self._peak[0])
        self.armed, self._fired, self._moving_since = True, False, None
        self._peak = (0.0, 0.0)


def calibrated_amplitude(excursions: Sequence[float], params: KickParams) -> float:
    """Return the amplitude threshold (m) from a baseline's movement excursions (the default without any)."""
    moves = [e for e in excursions if e >= params.min_amplitude_m]
    if not moves:
        return params.amplitude_m
    return max(params.calibration_fraction * float(np.median(moves)), params.min_amplitude_m)


@dataclass(frozen=True)
class DetectionScore:
    """Detected kicks against annotated ones."""

    true_kicks: int
    detected: int
    matched: int
    onset_error_s: tuple[float, ...]  # |detected onset - true onset| of each match

    @property
    def precision(self) -> float:
        """Return matched / detected (1 when nothing was detected and nothing was there)."""
        return self.matched / self.detected if self.detected else float(self.true_kicks == 0)

    @property
    def recall(self) -> float:
        """Return matched / true kicks."""
        return self.matched / self.true_kicks if self.true_kicks else 1.0

    def onset_p90_s(self) -> float | None:
        """Return the 90th percentile onset error (s), None without matches."""
        return float(np.percentile(self.onset_error_s, 90)) if self.onset_error_s else None


def score_detection(detected: Sequence[tuple[float, float]], truth: Sequence[tuple[float, float]]) -> DetectionScore:
    """Match detections (onset, detected s) to true kicks (onset, peak s) one to one, in time order.

    A detection matches the earliest unmatched true kick whose stroke (onset to peak, widened by 0.15 s
    before the onset) contains its detection instant: the reward answered that stroke.
    """
    used = [False] * len(truth)
    errors: list[float] = []
    for onset, det in detected:
        for i, (t_on, t_peak) in enumerate(truth):
            if not used[i] and t_on - 0.15 <= det <= t_peak + 0.15:
                used[i] = True
                errors.append(abs(onset - t_on))
                break
    return DetectionScore(len(truth), len(detected), len(errors), tuple(errors))
