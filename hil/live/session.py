"""A live session: `hil.session.session.Session` with the replay phase replaced by the pose stream.

    connect -> preflight -> arm -> takeoff -> OFFBOARD -> settle at the origin
            -> live: each sample -> pipeline -> rule -> guard -> setpoint, sent as it arrives
            -> hold -> land

Everything before and after the live phase, every failsafe and every way
down (Ctrl-C, the monitor, a lost vehicle) is the fly session's own. The
live phase adds its own ways out: the source's ``end`` record or the
session's duration (done), and a pose lost longer than ``pose_timeout_s``
(hover ``hover_s`` at the last target, then land: exit 1). Between samples
the last target is held at the stream's frame rate, so the vehicle's
offboard watchdog never starves on a dropout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from hil.live.feed import PoseFeed, Received
from hil.live.pipeline import AnkleFilter, Placement
from hil.live.record import FlightRows, LatencyLog
from hil.live.stream import PoseInfo, SourceClock
from hil.session.outcome import Stop
from hil.session.session import Session

Vec3 = tuple[float, float, float]
MIN_STEP_S = 1e-3  # s between two guarded setpoints when a sample arrives just after a held one


@dataclass(frozen=True)
class LiveTiming:
    """The live phase's bounds and horizon."""

    delay_s: tuple[float, float]  # s, the vehicle's identified delay per axis (x, z); (0, 0) without prediction
    predict: bool = True  # False: the filtered ankle as it was captured (the baseline)
    duration_s: float | None = None  # s of live phase, None: until the source ends
    pose_timeout_s: float = 1.0  # s without an accepted sample: the pose is lost
    hover_s: float = 2.0  # s of hover after a lost pose, then land


class LiveSession(Session):
    """Flies the pose stream through ``rule``; `run` returns the Outcome as the fly session does."""

    def __init__(self, *args: Any, feed: PoseFeed, ankle: AnkleFilter, rule: Any, timing: LiveTiming,
                 rows: FlightRows, latency: LatencyLog, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.feed, self.ankle, self.rule, self.timing = feed, ankle, rule, timing
        self.rows, self.latency = rows, latency
        self.placement: Placement | None = None
        self.counts = {"received": 0, "accepted": 0, "confidence": 0, "jump": 0, "reacquired": 0, "held": 0}
        self.ended_by: str | None = None
        self.last_target: Vec3 = self.plan.start  # m, lab: what the hold phase holds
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

    def _on_sample(self, got: Received) -> Vec3 | None:
        """Run one sample through the pipeline and send its setpoint at once; return the target (None: rejected)."""
        t_deq = time.monotonic()
        info = self._info()
        s = got.sample
        m = info.metres(s)
        lat = self._source_latency(got, info)
        d = self.timing.delay_s
        horizon = (lat + d[0], lat + d[1]) if self.timing.predict else (0.0, 0.0)
        est = self.ankle.step(s.t, m, s.confidence, horizon)
        t_filter = time.monotonic()
        self.counts["received"] += 1
        if not est.accepted:
            self.counts[est.reason] += 1
            self.latency.add(s.frame, False, est.reason, lat * 1000.0, (got.wall, t_deq, t_filter))
            return None
        self.counts["accepted"] += 1
        self.counts["reacquired"] += int(est.reacquired)
        if self.placement is None:
            self.placement = Placement(self.plan.start, self.profile.placement.scale, m)
        now = self.clock.now()
        target = self.rule.target(now, self.placement.lab(est.predicted), self.placement.lab(est.filtered), est)
        t_rule = time.monotonic()
        t = max(now, self._last_guard_t + MIN_STEP_S)
        sp = self.guard.apply(t, target, None, None, self._yaw)
        t_guard = time.monotonic()
        self.client.send_setpoint(sp.pos, sp.vel, sp.acc, sp.yaw, time_boot_ms=int(round(t * 1000.0)))
        t_sent = time.monotonic()
        self._last_guard_t = t
        self.outcome.sent += 1
        self.outcome.send_times.append(t)
        self.rows.ankle(now - (t_sent - got.wall) - lat, self.placement.lab(m))
        self.latency.add(s.frame, True, None, lat * 1000.0, (got.wall, t_deq, t_filter, t_rule, t_guard, t_sent))
        return target

    def _replay(self) -> None:
        self._phase("live")
        timing = self.timing
        self.feed.start()
        start = self.clock.now()
        last_pose = time.monotonic()
        hold = self.plan.start
        while True:
            got = self.feed.get(min(0.5 * self._period, 0.02))
            if got is not None:
                target = self._on_sample(got)
                if target is not None:
                    hold, last_pose = target, time.monotonic()
                    self.last_target = target
            self.rule.tick(self.clock.now())
            if got is None and self.clock.now() - self._last_guard_t >= 1.5 * self._period:
                hold = self.rule.target(self.clock.now(), hold, hold, None) if self.rule.moves_alone else hold
                self._stream_point(hold)
                self.counts["held"] += 1
            self._check()
            if self.feed.ended.is_set() and got is None:
                self.ended_by = "the source ended the stream"
                return
            if timing.duration_s is not None and self.clock.now() - start >= timing.duration_s:
                self.ended_by = f"the session's {timing.duration_s:g} s"
                return
            if time.monotonic() - last_pose > timing.pose_timeout_s:
                self._pose_lost(hold, time.monotonic() - last_pose)

    def _pose_lost(self, hold: Vec3, silent_s: float) -> None:
        """Hover at ``hold`` for the hover time, then raise Stop: land."""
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
