"""Runtime monitors for a flight: fence breach, stale mocap/estimate, lost link.

The session (`hil fly`) feeds the monitor what it observes and polls it at
its own loop rate; the monitor decides, the session acts:

- vehicle position outside the fence (the fence itself, not minus the
  margin: the margin is the room for tracking error) -> the profile's
  failsafe action (``land`` or ``hold``); from the takeoff on: while
  ``climbing`` (the vehicle rising from the floor through the fence's lower
  face) every face but the floor is watched, so a climb through the ceiling
  or out of the sides fires as soon as it happens;
- mocap sample / position estimate older than ``failsafe.mocap_timeout_s``
  -> the failsafe action;
- vehicle telemetry older than ``failsafe.link_timeout_s`` -> ``abort``
  (the host can no longer command the vehicle; the session reports and
  exits 1, the vehicle's own offboard-loss failsafe takes over).

All times are seconds on one clock of the caller's choosing (vehicle time
or host monotonic), the same for every call. Ages count only time the host
was running to hear: what the caller's ``stalled`` clock says the host
spent waiting for a CPU between two polls (read on the polling thread; a
busy machine deschedules the receive threads with it) is not counted against the estimate or the
link until they are heard again. A stream that really died fires once the
host has run for the timeout. The first trigger latches:
`poll` keeps returning it, so a flight that went wrong stays wrong until the
session ends. Later distinct causes are still recorded (`triggers`) for the
run directory.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from safety.geofence import Geofence
from safety.profile import LabProfile

ABORT = "abort"


@dataclass(frozen=True)
class Trigger:
    """One failsafe decision of the runtime monitor."""

    t: float  # s, when the condition was detected (caller's clock)
    cause: str  # human-readable, with the measured value and the limit
    action: str  # "land" | "hold" | "abort"
    kind: str = ""  # "fence" | "estimate" | "link": what fired

    def as_dict(self) -> dict[str, object]:
        """Return the trigger as a JSON-ready mapping (``t``, ``cause``, ``action``, ``kind``)."""
        return {"t": self.t, "cause": self.cause, "action": self.action, "kind": self.kind}


class RuntimeMonitor:
    """Watches a flight against the lab profile's fence and failsafe timeouts.

    Parameters
    ----------
    profile
        The lab profile (``fence``, ``failsafe``).
    t0
        Start of monitoring (s): the estimate and link ages count from here
        until the first update. None: the first `poll` time.
    watch_estimate
        False when the flight has no mocap/external estimate stream to watch.
    stalled
        The seconds the host has spent runnable but not running, a cumulative clock read at each `poll`
        (`hil.session.scheduler.RunQueueWait`); None: every second counts.
    """

    def __init__(self, profile: LabProfile, t0: float | None = None, watch_estimate: bool = True,
                 stalled: Callable[[], float] | None = None) -> None:
        self.profile = profile
        self.fence = Geofence.outer(profile)
        self.action = profile.failsafe.action
        self.mocap_timeout_s = profile.failsafe.mocap_timeout_s
        self.link_timeout_s = profile.failsafe.link_timeout_s
        self.watch_estimate = watch_estimate
        self.climbing = False  # True during the takeoff: the floor face is not watched, the others are
        self._t0 = t0
        self._last_estimate: float | None = None
        self._last_link: float | None = None
        self._latched: Trigger | None = None
        self._triggers: list[Trigger] = []
        self._kinds: set[str] = set()
        self._stalled = stalled
        self._last_poll: tuple[float, float] | None = None  # (caller's s, stalled s) at the previous poll
        self._unheard = {"estimate": 0.0, "link": 0.0}  # s of host stall since each was last heard

    # -- observations --------------------------------------------------------------------------

    def update_position(self, t: float, pos: Sequence[float]) -> Trigger | None:
        """Record the vehicle's measured position (m, lab frame); return the trigger it fired, if any."""
        p = (float(pos[0]), float(pos[1]), float(pos[2]))
        if all(math.isfinite(v) for v in p) and self.fence.contains(p):
            return None
        if self.climbing and all(math.isfinite(v) for v in p) and p[2] < self.fence.lo[2]:
            p = (p[0], p[1], self.fence.lo[2])  # below the fence's floor face while rising: only x, y count
            if self.fence.contains(p):
                return None
        if not all(math.isfinite(v) for v in p):
            cause = f"vehicle position is not finite {p}"
        else:
            axis, value, limit = self._worst_face(p)
            cause = (
                f"vehicle left the fence: {axis} = {value:.3f} m beyond {limit:.3f} m "
                f"({-self.fence.distance_to_boundary(p):.3f} m outside)"
            )
        return self._fire(float(t), "fence", cause, self.action)

    def update_estimate(self, t: float) -> None:
        """Record that a mocap sample / position estimate arrived at ``t`` (s)."""
        self._last_estimate = float(t)
        self._unheard["estimate"] = 0.0

    def update_link(self, t: float) -> None:
        """Record that vehicle telemetry arrived at ``t`` (s)."""
        self._last_link = float(t)
        self._unheard["link"] = 0.0

    # -- decisions -----------------------------------------------------------------------------

    def poll(self, now: float) -> Trigger | None:
        """Return the latched trigger (the first one), checking the timeouts at ``now`` (s); None if all is well."""
        now = float(now)
        if self._t0 is None:
            self._t0 = now
        self._count_stall(now)
        if "link" not in self._kinds:
            age, since = self._age(self._last_link, now, "link")
            if age > self.link_timeout_s:
                self._fire(now, "link",
                           f"no vehicle telemetry for {age:.3f} s{since} (link_timeout_s {self.link_timeout_s:g} s)",
                            ABORT)
        if self.watch_estimate and "estimate" not in self._kinds:
            age, since = self._age(self._last_estimate, now, "estimate")
            if age > self.mocap_timeout_s:
                self._fire(
                    now, "estimate",
                    f"mocap/position estimate {age:.3f} s old{since} (mocap_timeout_s {self.mocap_timeout_s:g} s)",
                    self.action,
                )
        return self._latched

    def triggers(self) -> list[Trigger]:
        """Return every trigger recorded, in the order they fired (each kind once); the first is the latched one."""
        return list(self._triggers)

    def records(self) -> list[dict[str, object]]:
        """Return `triggers` as JSON-ready mappings, for the run directory."""
        return [tr.as_dict() for tr in self._triggers]

    def failsafe_record(self) -> dict[str, object] | None:
        """Return the latched trigger as metrics.json ``safety.failsafe`` (None when nothing fired)."""
        return None if self._latched is None else self._latched.as_dict()

    # -- internals -----------------------------------------------------------------------------

    def _count_stall(self, now: float) -> None:
        """Add the host's stall since the previous poll (if any) to what each stream is excused."""
        if self._stalled is None:
            return
        waited = self._stalled()
        if self._last_poll is not None:
            stall = min(now - self._last_poll[0], waited - self._last_poll[1])
            if stall > 0.0:
                for kind in self._unheard:
                    self._unheard[kind] += stall
        self._last_poll = (now, waited)

    def _age(self, last: float | None, now: float, kind: str) -> tuple[float, str]:
        excused = self._unheard[kind]
        note = f", {excused:.3f} s of host stall not counted" if excused > 0.0 else ""
        if last is not None:
            return now - last - excused, note
        start = self._t0 if self._t0 is not None else now
        return now - start - excused, " (none received since monitoring started)" + note

    def _fire(self, t: float, kind: str, cause: str, action: str) -> Trigger | None:
        if kind in self._kinds:
            return None
        trigger = Trigger(t, cause, action, kind)
        self._kinds.add(kind)
        self._triggers.append(trigger)
        if self._latched is None:
            self._latched = trigger
        return trigger

    def _worst_face(self, p: tuple[float, float, float]) -> tuple[str, float, float]:
        """Return (axis, value, limit) of the face ``p`` is furthest beyond."""
        best = ("x", p[0], self.fence.lo[0])
        worst = -math.inf
        for i, axis in enumerate("xyz"):
            for limit, excess in ((self.fence.lo[i], self.fence.lo[i] - p[i]),
                                  (self.fence.hi[i], p[i] - self.fence.hi[i])):
                if excess > worst:
                    worst, best = excess, (axis, p[i], limit)
        return best
