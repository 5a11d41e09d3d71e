"""The bundled dataset: 13 SYNTHETIC infant ankle trajectories with the paper's trial ids and durations.

The paper's digitized ankle paths are not public, so kickflight ships synthetic
stand-ins made by a seeded generator. They have the paper's ids and segment
durations (Table I, bold segments) and the character the paper reports per
trial, at a video rate of 29.97 or 30 fps. They are *not* the paper's data.

Generator model (per trial, seeded, pure Python ``random.random`` so the files
regenerate byte for byte on any machine):

1. Posture. The ankle rests at a posture (held extension, mid, or held
   flexion). A kick moves it along a flexion direction in the sagittal x-z
   plane (towards the hip and up; ``angle_deg`` from horizontal) and back.
2. Events, drawn until the segment is covered: a *rhythmic bout* (several
   alternating flexion/extension strokes without pauses, Thelen 1979's
   rhythmical stereotypies), an *aperiodic kick* (one flexion, a short hold,
   one extension), or a *pause* (a held posture that drifts slowly, sometimes
   with chattering). Event shares, excursions and stroke times are per trial.
3. Strokes are minimum-jerk (Flash & Hogan 1985: bell-shaped speed, peak
   speed 1.875 A/T, peak acceleration 5.77 A/T^2). Excursions A are 3-19 cm
   and stroke times 0.2-0.6 s; T is lengthened when needed so the peak speed
   stays <= 0.9 m/s and the peak acceleration <= 30 m/s^2 (the ranges of
   published infant kicking kinematics: Thelen 1985,
   Jensen et al. 1994, Jeng et al. 2002; Trujillo-Priego & Smith 2017 report
   leg-movement durations of 0.23-0.33 s from ankle-worn sensors).
4. Chattering: bursts of small (1.5-3 mm) 6-10 Hz jitter under a Hann window.
5. Digitization: a human clicking the ankle errs by about half a pixel
   (Gaussian, sd 0.4 px), and positions are whole pixels of ``m_per_px``
   (0.9-1.4 mm: a ~25 cm infant leg spans ~200 px in a 480p video). This is
   the quantization that ``trajectories.smoothing`` must not turn into speed
   spikes. Paths start at (0, 0).

Frame rates: the paper drove the robot at each video's rate (29.97 or 30 fps)
without listing them. A video has a whole number of frame intervals, so the
paper's durations pin the rate down: S4-T1 (11.87 s) and S5-T2 (8.60 s) are
only reachable at 30 fps, S2, S3, S9 and S10 only at 29.97 fps; S1-T1, S6-T1,
S7-T2 and S8-T1 fit both and get 29.97 fps (NTSC, like the majority). Each
trial has n samples with (n-1)/fps equal to the paper's duration at 2 decimals.

``python -m trajectories.dataset --write`` regenerates ``trajectories/data/*.csv``;
``--check`` exits 1 if a shipped file differs from what the generator makes.
"""

from __future__ import annotations

import argparse
import math
import random
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from trajectories.csvio import format_csv, read_csv, write_text_atomic
from trajectories.errors import InputError
from trajectories.trajectory import Trajectory

DATA_DIR = Path(__file__).resolve().parent / "data"
MAX_SPEED = 0.9  # m/s, peak ankle speed of infant kicks (Thelen 1985, Jensen et al. 1994, Jeng et al. 2002)
MAX_ACCEL = 30.0  # m/s^2, upper end of infant kick accelerations (the same studies)
DIGITIZATION_SD_PX = 0.4  # px, manual point-clicking error
GENERATOR_VERSION = "1"


@dataclass(frozen=True)
class Style:
    """How one synthetic trial moves; lengths in m, times in s, angles in deg."""

    rest: str  # "extension" | "mid" | "flexion": the posture the ankle holds
    share: tuple[float, float, float]  # probabilities of (rhythmic bout, aperiodic kick, pause)
    amp: tuple[float, float]  # m, stroke excursion range
    stroke: tuple[float, float]  # s, stroke duration range
    pause: tuple[float, float]  # s, pause duration range
    cycles: tuple[int, int]  # flexion/extension cycles per rhythmic bout
    angle_deg: tuple[float, float]  # stroke direction from horizontal: mean, sd
    chatter_m: float  # m, chattering amplitude (0: none)
    chatter_share: float  # probability a pause has a chattering burst
    m_per_px: float  # m per pixel of the imagined video
    seed: int


@dataclass(frozen=True)
class Trial:
    """One bundled trial: the paper's id and duration, our fps, and its character."""

    id: str
    duration_s: float  # s, paper Table I (bold segments)
    fps: float  # frames/s
    character: str  # one line, from the paper's discussion of the trial
    style: Style

    @property
    def samples(self) -> int:
        """Number of frames n with (n-1)/fps equal to duration_s at 2 decimals."""
        return int(round(self.duration_s * self.fps)) + 1


_s = Style  # a short name for the table below


MIXED = "mixed rhythmic bouts, aperiodic kicks and pauses"
TRIALS: tuple[Trial, ...] = (
    Trial("S1-T1", 25.33, 29.97, MIXED,
          _s("extension", (0.35, 0.35, 0.30), (0.04, 0.12), (0.22, 0.50), (0.4, 2.0), (2, 5), (45, 15), 0.002, 0.4,
             0.0012, 101)),
    Trial("S2-T1", 9.98, 29.97, "mostly held extension, few small kicks",
          _s("extension", (0.10, 0.30, 0.60), (0.03, 0.07), (0.35, 0.60), (1.0, 3.0), (2, 3), (40, 10), 0.0015, 0.3,
             0.0011, 201)),
    Trial("S2-T4", 10.24, 29.97, "mostly held extension, few small kicks",
          _s("extension", (0.10, 0.30, 0.60), (0.03, 0.08), (0.35, 0.60), (1.0, 3.0), (2, 3), (40, 10), 0.0015, 0.3,
             0.0011, 204)),
    Trial("S2-T5", 9.74, 29.97, "mostly held extension, few small kicks",
          _s("extension", (0.10, 0.30, 0.60), (0.03, 0.07), (0.35, 0.60), (1.0, 3.0), (2, 3), (40, 10), 0.0015, 0.3,
             0.0011, 205)),
    Trial("S3-T3", 9.31, 29.97, "held extension, smooth",
          _s("extension", (0.0, 0.20, 0.80), (0.03, 0.05), (0.45, 0.60), (1.5, 4.0), (2, 2), (35, 10), 0.0, 0.0, 0.0009,
             303)),
    Trial("S4-T1", 11.87, 30.0, "knee held near 90 deg: vertical kicks, almost no x motion",
          _s("mid", (0.40, 0.40, 0.20), (0.05, 0.12), (0.30, 0.50), (0.4, 1.5), (2, 4), (88, 2), 0.0015, 0.3, 0.0012,
             401)),
    Trial("S5-T2", 8.60, 30.0, "quick sustained cyclic kicking",
          _s("extension", (0.90, 0.10, 0.0), (0.08, 0.12), (0.20, 0.26), (0.05, 0.2), (6, 12), (50, 8), 0.002, 0.0,
             0.0013, 502)),
    Trial("S6-T1", 30.73, 29.97, "aperiodic kicks between pauses, large x motion",
          _s("extension", (0.20, 0.50, 0.30), (0.05, 0.14), (0.20, 0.45), (0.5, 2.5), (2, 4), (30, 15), 0.002, 0.4,
             0.0012, 601)),
    Trial("S7-T2", 8.17, 29.97, "vigorous large kicks, rhythmic",
          _s("extension", (0.60, 0.30, 0.10), (0.08, 0.17), (0.20, 0.40), (0.2, 0.8), (3, 6), (50, 12), 0.003, 0.5,
             0.0014, 702)),
    Trial("S8-T1", 163.33, 29.97, "long session, all patterns",
          _s("extension", (0.30, 0.30, 0.40), (0.03, 0.10), (0.25, 0.55), (1.0, 6.0), (2, 6), (45, 15), 0.002, 0.4,
             0.0010, 801)),
    Trial("S9-T1", 46.98, 29.97, "held flexion, smooth",
          _s("flexion", (0.05, 0.25, 0.70), (0.02, 0.05), (0.40, 0.60), (1.5, 5.0), (2, 2), (45, 10), 0.0, 0.0, 0.0010,
             901)),
    Trial("S9-T2", 9.54, 29.97, "held flexion, smooth",
          _s("flexion", (0.05, 0.25, 0.70), (0.02, 0.05), (0.40, 0.60), (1.5, 4.0), (2, 2), (45, 10), 0.0, 0.0, 0.0010,
             902)),
    Trial("S10-T1", 20.92, 29.97, MIXED,
          _s("extension", (0.30, 0.40, 0.30), (0.04, 0.10), (0.25, 0.50), (0.5, 2.5), (2, 5), (45, 15), 0.002, 0.4,
             0.0012, 1001)),
)
_BY_ID = {tr.id: tr for tr in TRIALS}


def bundled_ids() -> tuple[str, ...]:
    """Return the ids of the bundled synthetic trials, in the paper's order."""
    return tuple(tr.id for tr in TRIALS)


def trial(trial_id: str) -> Trial:
    """Return the Trial spec of ``trial_id`` (InputError listing the valid ids otherwise)."""
    try:
        return _BY_ID[trial_id]
    except KeyError:
        raise InputError(f"{trial_id}: not a bundled trial (valid: {', '.join(bundled_ids())})") from None


class _Rng:
    """Uniform and Gaussian draws built on ``random.random`` alone, whose stream Python keeps stable."""

    def __init__(self, seed: int) -> None:
        self._r = random.Random(seed)

    def uniform(self, lo: float, hi: float) -> float:
        return lo + (hi - lo) * self._r.random()

    def integer(self, lo: int, hi: int) -> int:
        return lo + min(int(self._r.random() * (hi - lo + 1)), hi - lo)

    def gauss(self) -> float:
        u1 = 1.0 - self._r.random()  # (0, 1]: log is finite
        u2 = self._r.random()
        return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)

    def choice(self, weights: tuple[float, ...]) -> int:
        u = self._r.random() * sum(weights)
        acc = 0.0
        for k, w in enumerate(weights):
            acc += w
            if u < acc:
                return k
        return len(weights) - 1


def _stroke_time(rng: _Rng, amp: float, lo: float, hi: float) -> float:
    """Return a stroke duration in [lo, hi], lengthened so min-jerk peaks respect MAX_SPEED and MAX_ACCEL."""
    t = rng.uniform(lo, hi)
    return max(t, 1.875 * amp / MAX_SPEED, math.sqrt(5.7735 * amp / MAX_ACCEL))


def _knots(tr: Trial, rng: _Rng) -> tuple[list[float], list[tuple[float, float]],
                                         list[tuple[float, float, float, float]], list[tuple[float, float, float]]]:
    """Return knot times (s), knot positions (m), chattering bursts (t0, dur, amp, hz) and kicks covering the trial.

    A kick is each stroke away from the held posture (the flexion of a flexion/extension cycle, or the
    extension of a held flexion): (onset s, peak s, excursion m), the stroke's start and end knots.
    """
    st = tr.style
    rest_depth = {"extension": 0.0, "mid": 0.05, "flexion": 0.10}[st.rest]
    sign = -1.0 if st.rest == "flexion" else 1.0  # a held flexion kicks by extending
    base = (0.0, 0.0)

    def along(depth: float, angle: float) -> tuple[float, float]:
        a = math.radians(angle)
        # flexion brings the ankle towards the hip (image -x) and up (+z)
        return (base[0] - depth * math.cos(a), base[1] + depth * math.sin(a))

    angle0 = st.angle_deg[0]
    times = [0.0]
    pts = [along(rest_depth, angle0)]
    bursts: list[tuple[float, float, float, float]] = []
    kicks: list[tuple[float, float, float]] = []
    end = tr.duration_s + 1.0

    def go(dt: float, p: tuple[float, float]) -> None:
        times.append(times[-1] + dt)
        pts.append(p)

    def stroke(p: tuple[float, float], kick: bool = False) -> None:
        # the time follows the distance really travelled (the held posture wanders)
        dist = math.hypot(p[0] - pts[-1][0], p[1] - pts[-1][1])
        go(_stroke_time(rng, dist, *st.stroke), p)
        if kick:
            kicks.append((times[-2], times[-1], dist))

    while times[-1] < end:
        kind = rng.choice(st.share)
        angle = angle0 + st.angle_deg[1] * rng.gauss()
        home = along(rest_depth + 0.006 * rng.gauss(), angle0)  # the held posture wanders a little
        if kind == 0:  # rhythmic bout: alternating flexion/extension strokes, no pauses
            amp0 = rng.uniform(*st.amp)
            for _ in range(rng.integer(*st.cycles)):
                amp = min(max(amp0 * (1.0 + 0.15 * rng.gauss()), st.amp[0]), st.amp[1])
                stroke(along(rest_depth + sign * amp, angle + 4.0 * rng.gauss()), kick=True)
                stroke(home)
        elif kind == 1:  # aperiodic kick: flex, a short hold, extend
            amp = rng.uniform(*st.amp)
            stroke(along(rest_depth + sign * amp, angle), kick=True)
            go(rng.uniform(0.04, 0.15), pts[-1])
            stroke(home)
        else:  # pause: a slow drift of the held posture, maybe chattering
            dur = rng.uniform(*st.pause)
            drift = (pts[-1][0] + 0.004 * rng.gauss(), pts[-1][1] + 0.004 * rng.gauss())
            if st.chatter_m > 0 and rng.uniform(0.0, 1.0) < st.chatter_share:
                bdur = min(dur, rng.uniform(0.5, 1.5))
                bursts.append((times[-1] + rng.uniform(0.0, dur - bdur), bdur, st.chatter_m * rng.uniform(0.75, 1.0),
                               rng.uniform(6.0, 10.0)))
            go(dur, drift)
    return times, pts, bursts, kicks


def _min_jerk(times: list[float], pts: list[tuple[float, float]], t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return x, z at ``t`` of the minimum-jerk path through the knots."""
    kt = np.asarray(times)
    kp = np.asarray(pts)
    seg = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    s = (t - kt[seg]) / (kt[seg + 1] - kt[seg])
    shape = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
    x = kp[seg, 0] + (kp[seg + 1, 0] - kp[seg, 0]) * shape
    z = kp[seg, 1] + (kp[seg + 1, 1] - kp[seg, 1]) * shape
    return x, z


def generate(trial_id: str) -> Trajectory:
    """Return the synthetic trajectory of ``trial_id``, exactly as shipped in ``trajectories/data``."""
    tr = trial(trial_id)
    st = tr.style
    rng = _Rng(st.seed)
    times, pts, bursts, _ = _knots(tr, rng)
    k = np.arange(tr.samples, dtype=np.float64)
    t = k / tr.fps
    x, z = _min_jerk(times, pts, t)
    chatter = [0.0] * tr.samples
    for t0, dur, amp, hz in bursts:
        for i in range(int(math.ceil(t0 * tr.fps)), min(tr.samples, int(math.floor((t0 + dur) * tr.fps)) + 1)):
            u = (i / tr.fps - t0) / dur
            if 0.0 <= u <= 1.0:
                chatter[i] += (amp * 0.5 * (1.0 - math.cos(2.0 * math.pi * u))
                               * math.sin(2.0 * math.pi * hz * (i / tr.fps - t0)))
    # chattering is mostly along the limb axis: split it 1:2 between x and z
    ch = np.asarray(chatter)
    x = x + 0.45 * ch
    z = z + 0.9 * ch
    noise = np.asarray([rng.gauss() for _ in range(2 * tr.samples)]).reshape(2, -1) * DIGITIZATION_SD_PX
    px = st.m_per_px
    ix = np.rint(x / px + noise[0]).astype(np.int64)
    iz = np.rint(z / px + noise[1]).astype(np.int64)
    return Trajectory(
        t=t,
        x=(ix - ix[0]) * px,
        z=(iz - iz[0]) * px,
        fps=tr.fps,
        id=tr.id,
        source="synthetic",
        metadata={"generator": f"trajectories.dataset v{GENERATOR_VERSION} seed {st.seed}", "m_per_px": f"{px:g}",
                  "character": tr.character},
    )


@dataclass(frozen=True)
class KickMark:
    """A kick the generator made: ground truth for kick detection (`hil.live.kicks`)."""

    onset_s: float  # s, the stroke leaves the held posture
    peak_s: float  # s, the stroke's far end (its velocity is zero again)
    amplitude_m: float  # m, the stroke's excursion


def kick_annotations(trial_id: str) -> tuple[KickMark, ...]:
    """Return the kicks of bundled trial ``trial_id`` that start within its duration, in time order.

    Drawn from the same seeded generator as `generate`, so they annotate the shipped file exactly.
    """
    tr = trial(trial_id)
    _, _, _, kicks = _knots(tr, _Rng(tr.style.seed))
    return tuple(KickMark(a, b, amp) for a, b, amp in kicks if a < tr.duration_s)


def data_path(trial_id: str) -> Path:
    """Return the path of the shipped CSV of ``trial_id``."""
    return DATA_DIR / f"{trial(trial_id).id}.csv"


@lru_cache(maxsize=None)
def load_bundled(trial_id: str) -> Trajectory:
    """Return the shipped (synthetic) trajectory ``trial_id`` read from ``trajectories/data``."""
    path = data_path(trial_id)
    if not path.exists():
        raise InputError(f"{path}: bundled trial file missing; run `python -m trajectories.dataset --write`")
    return read_csv(path)


def main(argv: list[str] | None = None) -> int:
    """Regenerate (``--write``) or verify (``--check``) the shipped CSV files; return the exit code."""
    p = argparse.ArgumentParser(prog="python -m trajectories.dataset",
                                description="Regenerate or verify the bundled synthetic trials.")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="write trajectories/data/*.csv")
    g.add_argument("--check", action="store_true",
                   help="exit 1 unless the shipped files match the generator byte for byte")
    args = p.parse_args(argv)
    bad = []
    for tid in bundled_ids():
        text = format_csv(generate(tid)).encode("utf-8")
        path = data_path(tid)
        if args.write:
            write_text_atomic(path, text)
            print(f"wrote {path.name} ({len(text)} bytes)")
        elif not path.exists() or path.read_bytes() != text:
            bad.append(path.name)
    if args.check:
        if bad:
            print(f"error: {len(bad)} shipped file(s) differ from the generator: {', '.join(bad)}", file=sys.stderr)
            return 1
        print(f"ok: {len(TRIALS)} synthetic trials match the generator byte for byte")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
