"""`hil pose replay`: a trial published on the pose stream as a camera and estimator would publish it.

The frame plan is made up front from the seed (``plan_frames``), so a run is
reproducible and a test can hold the truth beside what was published:
frame k is captured at ``k / fps`` (the trial resampled to the camera's fps),
published ``latency + jitter`` later (never before the previous frame: a
camera pipeline does not reorder), or dropped; a low-confidence frame carries
the true position with a confidence below any sane gate; an outlier frame
jumps ``outlier_m`` away (a mislabelled keypoint) with full confidence.
"""

from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from hil.live.stream import PoseInfo, PoseSample, StreamState, info_key, sample_key
from trajectories.errors import InputError

INFO_PERIOD_S = 1.0  # s between info records while streaming
GOOD_CONFIDENCE = (0.85, 1.0)  # an estimator's confidence on a clean frame (uniform)
LOW_CONFIDENCE = (0.0, 0.3)  # ... on a frame it is unsure of


class FrameKind(enum.StrEnum):
    """What the replay did with a frame (its truth file's ``kind``)."""

    OK = "ok"
    DROPPED = "dropped"
    LOW_CONFIDENCE = "low_confidence"
    OUTLIER = "outlier"


@dataclass(frozen=True)
class ReplayOptions:
    """The camera being imitated; probabilities per frame, seeded."""

    fps: float | None = None  # Hz, None: the trial's own
    latency_s: float = 0.03  # s, mean capture-to-publish latency (exposure, transfer, pose estimation)
    jitter_s: float = 0.003  # s, standard deviation of that latency (truncated at 0)
    drop: float = 0.0  # probability that a frame is never published
    low_confidence: float = 0.0  # probability that a frame comes with a low confidence
    outliers: float = 0.0  # probability that a frame's position jumps
    outlier_m: float = 0.15  # m, size of an outlier jump
    dropout: tuple[float, float] | None = None  # (start s, duration s): the source publishes nothing then
    repeat: int = 1  # play the trial this many times, each pass starting where the last one ended
    seed: int = 0

    def __post_init__(self) -> None:
        checks = (("--fps", self.fps is None or (math.isfinite(self.fps) and 1.0 <= self.fps <= 1000.0)),
                  ("--latency-ms", math.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 5.0),
                  ("--jitter-ms", math.isfinite(self.jitter_s) and 0.0 <= self.jitter_s <= 1.0),
                  ("--drop", 0.0 <= self.drop < 1.0), ("--low-confidence", 0.0 <= self.low_confidence < 1.0),
                  ("--outliers", 0.0 <= self.outliers < 1.0),
                  ("--outlier-m", math.isfinite(self.outlier_m) and 0.0 < self.outlier_m <= 10.0),
                  ("--repeat", 1 <= self.repeat <= 1000))
        for option, ok in checks:
            if not ok:
                raise InputError(f"{option}: out of range")
        if self.dropout is not None and not (self.dropout[0] >= 0.0 and 0.0 < self.dropout[1] <= 3600.0):
            raise InputError("--dropout START:DURATION: START >= 0 and 0 < DURATION <= 3600 s")


@dataclass(frozen=True, eq=False)
class FramePlan:
    """Every frame of a replay, decided before the first is published (arrays of one row per frame)."""

    frame: np.ndarray  # (N,) int, the camera's frame index
    t: np.ndarray  # (N,) s from the first capture
    publish: np.ndarray  # (N,) s from the first capture, non-decreasing
    x: np.ndarray  # (N,) m, what is published (true position, or the outlier)
    z: np.ndarray  # (N,) m
    true_x: np.ndarray  # (N,) m, the trial's position at t
    true_z: np.ndarray  # (N,) m
    confidence: np.ndarray  # (N,)
    kind: tuple[FrameKind, ...]
    fps: float  # Hz

    @property
    def n(self) -> int:
        """Number of frames (published or not)."""
        return int(self.frame.shape[0])


def _passes(traj, repeat: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (t, x, z) of ``repeat`` passes of ``traj``, each continuing from where the previous ended."""
    t0, x0, z0 = (np.asarray(a, dtype=float) for a in (traj.t, traj.x, traj.z))
    period = float(t0[-1] - t0[0]) + 1.0 / float(traj.fps)
    ts, xs, zs = [], [], []
    for k in range(repeat):
        dx = (x0[-1] - x0[0]) * k
        dz = (z0[-1] - z0[0]) * k
        ts.append(t0 - t0[0] + k * period)
        xs.append(x0 + dx)
        zs.append(z0 + dz)
    return np.concatenate(ts), np.concatenate(xs), np.concatenate(zs)


def plan_frames(traj, opts: ReplayOptions) -> FramePlan:
    """Return the frames of ``traj`` as ``opts``'s camera delivers them (seeded: the same plan every time)."""
    fps = float(opts.fps or traj.fps)
    t_src, x_src, z_src = _passes(traj, opts.repeat)
    n = int(math.floor(float(t_src[-1]) * fps)) + 1
    t = np.arange(n) / fps
    tx, tz = np.interp(t, t_src, x_src), np.interp(t, t_src, z_src)
    rng = np.random.default_rng(opts.seed)
    u = rng.random((n, 3))
    latency = np.maximum(opts.latency_s + opts.jitter_s * rng.standard_normal(n), 0.0)
    publish = np.maximum.accumulate(t + latency)
    conf = rng.uniform(*GOOD_CONFIDENCE, n)
    angle = rng.uniform(0.0, 2.0 * math.pi, n)
    x, z = tx.copy(), tz.copy()
    kinds: list[FrameKind] = []
    for k in range(n):
        in_dropout = opts.dropout is not None and opts.dropout[0] <= t[k] < opts.dropout[0] + opts.dropout[1]
        if in_dropout or u[k, 0] < opts.drop:
            kinds.append(FrameKind.DROPPED)
        elif u[k, 1] < opts.low_confidence:
            kinds.append(FrameKind.LOW_CONFIDENCE)
            conf[k] = rng.uniform(*LOW_CONFIDENCE)
        elif u[k, 2] < opts.outliers:
            kinds.append(FrameKind.OUTLIER)
            x[k] += opts.outlier_m * math.cos(angle[k])
            z[k] += opts.outlier_m * math.sin(angle[k])
        else:
            kinds.append(FrameKind.OK)
    return FramePlan(frame=np.arange(n), t=t, publish=publish, x=x, z=z, true_x=tx, true_z=tz,
                     confidence=conf, kind=tuple(kinds), fps=fps)


def write_truth(path: str, plan: FramePlan, t0: float) -> None:
    """Write ``frame,t,x,z,true_x,true_z,confidence,kind`` (t on the source clock, s) for scoring a live run."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("frame,t,x,z,true_x,true_z,confidence,kind\n")
        for k in range(plan.n):
            fh.write(f"{plan.frame[k]},{t0 + plan.t[k]:.6f},{plan.x[k]:.6f},{plan.z[k]:.6f},{plan.true_x[k]:.6f},"
                     f"{plan.true_z[k]:.6f},{plan.confidence[k]:.4f},{plan.kind[k]}\n")


@dataclass
class ReplayCounts:
    """What a replay published."""

    published: int = 0
    dropped: int = 0
    late_ms_max: float = 0.0  # ms, the worst publish behind its planned instant (a loaded machine)


def publish_plan(session, subject: str, keypoint: str, plan: FramePlan, source: str, *,
                 t0: float | None = None, clock: Callable[[], float] = time.monotonic,
                 stop: Callable[[], bool] = lambda: False) -> ReplayCounts:
    """Publish ``plan`` on ``session`` in real time, from capture instant ``t0`` (source clock; default now)."""
    pub = session.declare_publisher(sample_key(subject, keypoint))
    info_pub = session.declare_publisher(info_key(subject))
    info = PoseInfo(fps=plan.fps, source=source)
    t0 = clock() if t0 is None else t0
    info_pub.put(info.encode())
    next_info = clock() + INFO_PERIOD_S
    counts = ReplayCounts()
    for k in range(plan.n):
        if stop():
            break
        due = t0 + float(plan.publish[k])
        _sleep_until(due, clock)  # a dropped frame takes its time too: the camera keeps its rate
        if plan.kind[k] is FrameKind.DROPPED:
            counts.dropped += 1
            continue
        counts.late_ms_max = max(counts.late_ms_max, (clock() - due) * 1000.0)
        pub.put(PoseSample(t=t0 + float(plan.t[k]), frame=int(plan.frame[k]), x=float(plan.x[k]),
                           y=float(plan.z[k]), confidence=float(plan.confidence[k])).encode())
        counts.published += 1
        if clock() >= next_info:
            info_pub.put(info.encode())
            next_info += INFO_PERIOD_S
    info_pub.put(PoseInfo(fps=plan.fps, source=source, state=StreamState.END).encode())
    return counts


def _sleep_until(due: float, clock: Callable[[], float]) -> None:
    while True:
        left = due - clock()
        if left <= 0.0:
            return
        time.sleep(min(left, 0.02))


def wait_for_subscriber(session, subject: str, keypoint: str, timeout_s: float,
                        stop: Callable[[], bool] = lambda: False) -> bool:
    """Return True once a subscriber matches the sample key (within ``timeout_s``), False on timeout."""
    pub = session.declare_publisher(sample_key(subject, keypoint))
    end = time.monotonic() + timeout_s
    try:
        while time.monotonic() < end and not stop():
            if pub.matching_status.matching:
                return True
            time.sleep(0.02)
        return False
    finally:
        pub.undeclare()


def parse_span(text: str, option: str) -> tuple[float, float]:
    """Return (start, duration) of ``START:DURATION``; InputError naming ``option``."""
    parts: Sequence[str] = text.split(":")
    try:
        start, dur = (float(p) for p in parts)
    except ValueError:
        raise InputError(f"{option} {text!r}: must be START:DURATION in seconds") from None
    return start, dur
