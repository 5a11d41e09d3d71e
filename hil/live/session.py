"""A live session: `hil.session.session.Session` with the replay phase replaced by the pose stream.

    connect -> preflight -> arm -> takeoff -> OFFBOARD -> settle at the origin
            -> live: each sample -> pipeline -> kick detector -> the phase's rule -> guard -> setpoint,
               sent as it arrives; phases (`hil.live.protocol`) switch the rule on the session clock
            -> hold -> land

Everything before and after the live phase, every failsafe and every way
down (Ctrl-C, the monitor, a lost vehicle) is the fly session's own. The
live phase adds its own ways out: the source's ``end`` record or the last
phase's end (done), and a pose lost longer than ``pose_timeout_s`` (before
the first sample: ``FIRST_SAMPLE_S``; hover ``hover_s`` at the last target,
then land: exit 1). Between samples the
last target is held (or the rule's motion continued: a bob) at the stream's
frame rate, so the vehicle's offboard watchdog never starves on a dropout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from firmware_model.wire.frames import Vec3
from hil.live.feed import PoseFeed, Received
from hil.live.kicks import KickDetector, calibrated_amplitude
from hil.live.pipeline import AnkleFilter, Placement
from hil.live.protocol import Phase
from hil.live.record import FlightRows, LatencyLog
from hil.live.stream import PoseInfo, SourceClock
from hil.session.outcome import Stop
from hil.session.scheduler import RunQueueWait
from hil.session.session import Session

MIN_STEP_S = 1e-3  # s between two guarded setpoints when a sample arrives just after a held one
# s the first sample may take once the session subscribes: a source that starts on the subscription
# (`hil pose replay --wait-subscriber`) needs a moment to see it; after that, --pose-timeout
FIRST_SAMPLE_S = 5.0


@dataclass(frozen=True)
class LiveTiming:
    """The live phase's horizon and bounds."""

    delay_s: tuple[float, float]  # s, the vehicle's identified delay per axis (x, z)
    predict: bool = True  # False: the filtered ankle as it was captured (the baseline)
    pose_timeout_s: float = 1.0  # s without an accepted sample: the pose is lost
    hover_s: float = 2.0  # s of hover after a lost pose, then land


@dataclass(frozen=True)
class PhaseRecord:
    """When a phase ran (session s) and what it counted."""

    name: str
    rule: str
    start: float
    end: float
    amplitude_m: float  # the kick amplitude threshold in force during it


class LiveSession(Session):
    """Flies the pose stream through the phases' rules; `run` returns the Outcome as the fly session does."""

    def __init__(self, *args: Any, feed: PoseFeed, ankle: AnkleFilter, detector: KickDetector,
                 phases: Sequence[Phase], make_rule: Callable[[Phase], Any], timing: LiveTiming,
                 rows: FlightRows, latency: LatencyLog, tap: Any = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.feed, self.ankle, self.detector, self.timing = feed, ankle, detector, timing
        self.tap = tap  # hil.fly.tap.Tap: session.mcap and the view get /pose, /kick, /reward, /live/phase
        self.phases, self.make_rule = tuple(phases), make_rule
        self.rows, self.latency = rows, latency
        self.placement: Placement | None = None
        self.counts = {"received": 0, "accepted": 0, "confidence": 0, "jump": 0, "reacquired": 0, "held": 0}
        self.ended_by: str | None = None
        self.last_target: Vec3 = self.plan.start  # m, lab: what the hold phase holds
        self.phase_log: list[PhaseRecord] = []
        self.kick_phase: list[str] = []  # the phase of each detected kick, in order
        self.rewards: list[tuple[Any, str, float]] = []  # (RewardRecord, phase, host monotonic s it was sent)
        self._phase_i = -1
        self._phase_start = 0.0
        self._phase_open = False
        self._t_guard = 0.0
        self.rule: Any = None
        self._runq = RunQueueWait()  # this (the session's) thread's run-queue wait: latency.csv runq_us
        self.client.add_listener(self._on_vehicle)

    def _on_vehicle(self, msg: Any, wall: float) -> None:
        if msg.get_type() == "LOCAL_POSITION_NED":
            s = self.client.status()
            if s.pos_zup is not None:
                self.rows.vehicle(s.position_boot_ms / 1000.0, s.pos_zup)

    def _info(self) -> PoseInfo:
        return self.feed.info or PoseInfo(fps=self.plan.fps, source="unknown")

    def _source_latency(self, got: Received, info: PoseInfo) -> float:
        """Return s from capture to receipt: measured when the source's clock is comparable, else declared."""
        if info.clock is SourceClock.MONOTONIC:
            return max(got.wall - got.sample.t, 0.0)
        if info.clock is SourceClock.REALTIME:
            return max(time.time() - (time.monotonic() - got.wall) - got.sample.t, 0.0)
        return info.latency_s or 0.0

    # -- phases ------------------------------------------------------------------------------
    def close_phase(self, now: float) -> None:
        """End the phase in progress at session time ``now`` (calibrating on it if it says so); idempotent."""
        if 0 <= self._phase_i < len(self.phases) and self._phase_open:
            self._phase_open = False
            ph = self.phases[self._phase_i]
            self.phase_log.append(PhaseRecord(ph.name, str(ph.rule), self._phase_start, now, self.detector.amplitude_m))
            if ph.calibrate:
                self.detector.amplitude_m = calibrated_amplitude(self.detector.excursions, self.detector.params)
                self.log(f"live: kick amplitude calibrated on {ph.name}: {self.detector.amplitude_m * 1000:.1f} mm "
                         f"({len(self.detector.excursions)} movements)")

    def _next_phase(self, now: float) -> bool:
        """Close the current phase, start the next; return False when none is left."""
        self.close_phase(now)
        self._phase_i += 1
        if self._phase_i >= len(self.phases):
            return False
        ph = self.phases[self._phase_i]
        self._phase_start = now
        self._phase_open = True
        self.rule = self.make_rule(ph)
        self._phase(f"live: {ph.name} ({ph.rule})")
        self._emit("/live/phase", {"t": round(now, 4), "phase": ph.name, "rule": str(ph.rule),
                                   "duration_s": ph.duration_s, "amplitude_m": round(self.detector.amplitude_m, 6)})
        return True

    def _phase_over(self, now: float) -> bool:
        d = self.phases[self._phase_i].duration_s
        return d is not None and now - self._phase_start >= d

    # -- one sample --------------------------------------------------------------------------
    def _on_sample(self, got: Received, runq0: float) -> Vec3 | None:
        """Run one sample through the pipeline and send its setpoint at once; return the target (None: rejected).

        ``runq0``: the thread's run-queue wait (s) read just before it waited for this sample, so latency.csv
        can tell the time the kernel kept it off a CPU from the time the pipeline took.
        """
        t_deq = time.monotonic()
        info = self._info()
        s = got.sample
        m = info.metres(s)
        lat = self._source_latency(got, info)
        d = self.timing.delay_s
        horizon = (lat + d[0], lat + d[1]) if self.timing.predict else (0.0, 0.0)
        est = self.ankle.step(s.t, m, s.confidence, horizon)
        self.counts["received"] += 1
        if not est.accepted:
            assert est.reason is not None  # AnkleFilter names why it rejects
            self.counts[est.reason] += 1
            self.latency.add(s.frame, False, est.reason, lat * 1000.0, (got.wall, t_deq, time.monotonic()),
                             self._runq() - runq0)
            self._emit_pose(got, m, None, est.reason, None)
            return None
        self.counts["accepted"] += 1
        # AnkleFilter accepts only with its filter started
        assert est.filtered is not None and est.velocity is not None and est.predicted is not None
        self.counts["reacquired"] += int(est.reacquired)
        if self.placement is None:
            self.placement = Placement(self.plan.start, self.profile.placement.scale, m)
        now = self.clock.now()
        kick = self.detector.step(s.t, est.filtered, est.velocity)
        t_filter = time.monotonic()
        reward = None
        if kick is not None:
            self.kick_phase.append(self.phases[self._phase_i].name)
            reward = self.rule.on_kick(now, kick)
        target = self.rule.target(now, self.placement.lab(est.predicted), self.placement.lab(est.filtered), est)
        t_rule = time.monotonic()
        t_sent = self._send_now(target, now, self.rule.feedforward(now))
        phase = self.phases[self._phase_i].name
        if reward is not None:
            self.rewards.append((reward, phase, t_sent))
        captured = now - (t_sent - got.wall) - lat  # session s of the capture instant
        self.rows.ankle(captured, self.placement.lab(m))
        self.latency.add(s.frame, True, None, lat * 1000.0, (got.wall, t_deq, t_filter, t_rule, self._t_guard, t_sent),
                         self._runq() - runq0)
        # the records after the setpoint is out: they cost the next sample, never this one
        self._emit_pose(got, m, captured, None, target)
        if kick is not None:
            self._emit("/kick", {"t": round(now, 4), "onset_s": kick.onset_s, "detected_s": kick.detected_s,
                                 "amplitude_m": round(kick.amplitude_m, 6), "speed": round(kick.speed, 4),
                                 "phase": phase})
        if reward is not None:
            self._emit("/reward", {"t": round(now, 4), "start": round(reward.t_start, 4),
                                   "height_m": round(reward.height_m, 4), "asked_m": round(reward.asked_m, 4),
                                   "outcome": reward.outcome, "phase": phase})
        return target

    def _emit(self, topic: str, doc: dict[str, Any]) -> None:
        if self.tap is not None:
            self.tap.emit(topic, doc)

    def _emit_pose(self, got: Received, m: tuple[float, float], captured: float | None, reason: str | None,
                   target: Vec3 | None) -> None:
        """Record one pose sample: as captured (camera-plane m), placed in the lab, and the target it gave."""
        if self.tap is None:
            return
        s, lab = got.sample, None if self.placement is None else self.placement.lab(m)
        self.tap.emit("/pose", {
            "t": round(s.t, 6), "t_session": None if captured is None else round(captured, 6), "frame": s.frame,
            "m": [round(m[0], 6), round(m[1], 6)], "confidence": round(float(s.confidence), 4),
            "accepted": reason is None, "reason": reason,
            "lab": None if lab is None else [round(c, 6) for c in lab],
            "target": None if target is None else [round(c, 6) for c in target]})

    def _send_now(self, target: Vec3, now: float, feedforward: tuple[Vec3, Vec3] | None) -> float:
        """Guard ``target`` (with the rule's velocity and acceleration, if any) and send it at once; return the host
        monotonic time it was sent."""
        t = max(now, self._last_guard_t + MIN_STEP_S)
        vel, acc = feedforward if feedforward is not None else (None, None)
        sp = self.guard.apply(t, target, vel, acc, self._yaw)
        self._t_guard = time.monotonic()
        self.client.send_setpoint(sp.pos, sp.vel, sp.acc, sp.yaw, time_boot_ms=int(round(t * 1000.0)))
        sent = time.monotonic()
        self._last_guard_t = t
        self.outcome.sent += 1
        self.outcome.send_times.append(t)
        return sent

    # -- the live phase ----------------------------------------------------------------------
    def _replay(self) -> None:
        self._next_phase(self.clock.now())
        self.feed.start()
        last_pose = time.monotonic()
        hold = self.plan.start
        while True:
            runq0 = self._runq()
            got = self.feed.get(min(0.5 * self._period, 0.02))
            if got is not None:
                target = self._on_sample(got, runq0)
                if target is not None:
                    hold, last_pose = target, time.monotonic()
                    self.last_target = target
            now = self.clock.now()
            self.rule.tick(now)
            if got is None and now - self._last_guard_t >= 1.5 * self._period:
                feedforward = None
                if self.rule.moves_alone:
                    hold = self.rule.target(now, hold, hold, None)
                    feedforward = self.rule.feedforward(now)
                self._stream_point(hold, feedforward)
                self.counts["held"] += 1
            self._check()
            if self.feed.ended.is_set() and got is None:
                self.ended_by = "the source ended the stream"
                self.close_phase(self.clock.now())
                return
            if self._phase_over(self.clock.now()) and not self._next_phase(self.clock.now()):
                self.ended_by = "the last phase ended"
                return
            silent = time.monotonic() - last_pose
            if silent > (self.timing.pose_timeout_s if self.placement is not None else FIRST_SAMPLE_S):
                self._pose_lost(hold, silent)

    def _pose_lost(self, hold: Vec3, silent_s: float) -> None:
        """Hover at ``hold`` for the hover time, then raise Stop: land."""
        self.close_phase(self.clock.now())  # the phase in progress ends here
        self._phase("pose lost: hover")
        cause = f"pose lost: no accepted sample on {self.feed.key} for {silent_s:.2f} s"
        self.log(f"live: {cause}; hovering {self.timing.hover_s:g} s, then landing")
        t_end = self.clock.now() + self.timing.hover_s
        while self.clock.now() < t_end:
            self._stream_point(hold)
            self._check()
        raise Stop(cause, "land", failsafe={"t": round(self.clock.observed(), 3), "cause": cause, "action": "land",
                                             "kind": "pose"})

    def _hold_last(self) -> None:
        self._phase("hold")
        last = self.last_target
        t_end = self.clock.now() + self.to.hold_s
        while self.clock.now() < t_end:
            self._stream_point(last)
            self._check()
        self.offboard = self.airborne = False
