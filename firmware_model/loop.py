"""The wall-clock schedule of the emulators' loops (`hil emulate`, MAVLink and CRTP faces): one owner.

Vehicle time advances in physics ticks (1 kHz of vehicle time). Tick k is due at the absolute wall time
``w0 + k / (tick_hz * speed)``, so sleeping never accumulates drift. Each cycle the loop asks ``target(now)``
for the tick to step to, steps there, then ``wait``s for the next tick's deadline (at most ``MIN_CYCLE_S``
after this cycle began), handing input that arrives meanwhile to the caller at once without moving the
deadline. Behind by more than ``MAX_CATCH_UP_S`` of wall time (a stopped or starved process), the schedule
slips instead of spiralling: vehicle time then trails wall time, counted in ``slips``. Every wake's lateness
(wake time minus deadline) is recorded for the loop's timing report.
"""

from __future__ import annotations

import math
import select
import time
from array import array
from collections.abc import Callable, Sequence

MIN_CYCLE_S = 0.001  # s of wall time: the loop wakes at most at 1 kHz
MAX_CATCH_UP_S = 0.25  # s of wall time: behind more than this, the schedule slips instead of spiralling
TIMING_SAMPLES = 2_000_000  # lateness samples kept (~33 min at 1 kHz)


def percentile(sorted_vals: Sequence[float], q: float) -> float:
    """Return the ``q`` quantile (nearest rank) of already sorted values; 0 for none."""
    if not sorted_vals:
        return 0.0
    return sorted_vals[min(len(sorted_vals) - 1, int(q * (len(sorted_vals) - 1) + 0.5))]


class WallSchedule:
    """Where vehicle time should be on the wall clock, for a loop that starts at tick ``ticks``."""

    def __init__(self, speed: float, ticks: int, tick_hz: float, hold: Callable[[], bool] | None = None) -> None:
        """``hold``: lockstep with a consumer: while it is true, vehicle time stands still (the schedule moves on
        without it), so a starved consumer slows the vehicle down instead of missing its time."""
        self.rate = tick_hz * speed  # ticks per wall second
        self.hold = hold
        self.held = False  # the last target() was held
        now = time.monotonic()
        self.w0 = now - ticks / self.rate
        self.started = now
        self.deadline = now
        self.late = array("d")  # s of wall time each wake came after its deadline
        self.slips = 0

    def woke(self, now: float) -> None:
        """Record the lateness of a wake at ``now`` (the first cycle has no deadline to be late for)."""
        if len(self.late) < TIMING_SAMPLES:
            self.late.append(now - self.deadline)

    def target(self, now: float, ticks: int, end: int | None = None) -> int:
        """Return the tick the schedule is at by ``now`` (capped at ``end``), slipping when too far behind."""
        self.held = self.hold is not None and self.hold()
        if self.held:
            self.w0 = now - ticks / self.rate  # held: the schedule restarts from here when released
            return ticks
        target = int((now - self.w0) * self.rate)
        if end is not None:
            target = min(target, end)
        if target - ticks > MAX_CATCH_UP_S * self.rate:
            self.slips += 1
            self.w0 += (target - ticks) / self.rate - MAX_CATCH_UP_S
            target = int((now - self.w0) * self.rate)
        return target

    def behind_s(self, now: float, ticks: int) -> float:
        """Return how far tick ``ticks`` trails the schedule at ``now``, in s of vehicle time."""
        return ((now - self.w0) * self.rate - ticks) / self.rate

    def wait(self, now: float, ticks: int, fds: Sequence[int], on_input: Callable[[], None]) -> None:
        """Wait for tick ``ticks + 1``'s deadline (at least MIN_CYCLE_S after ``now``).

        Readable ``fds`` meanwhile call ``on_input`` at once."""
        self.deadline = max(self.w0 + (ticks + 1) / self.rate, now + MIN_CYCLE_S)
        wait = self.deadline - time.monotonic()
        while wait > 0.0:
            ready, _, _ = select.select(fds, [], [], wait)
            if not ready:
                return
            on_input()  # answer at once (low command latency), keep the deadline of the next tick
            wait = self.deadline - time.monotonic()

    def lateness_ms(self) -> tuple[float, float, float]:
        """Return the p50, p99 and maximum lateness so far, in ms."""
        vals = sorted(self.late)
        return (percentile(vals, 0.5) * 1000.0, percentile(vals, 0.99) * 1000.0,
                (vals[-1] if vals else 0.0) * 1000.0)


class Events:
    """Where the physics must stop on its way to the schedule's tick: commander ticks, mocap frames, truth-log rows."""

    def __init__(self, ticks: int, commander_ticks: int, mocap_hz: float | None, truth_hz: float | None = None,
                 tick_hz: float = 1000.0) -> None:
        self.commander_ticks = commander_ticks
        self.mocap_period = tick_hz / mocap_hz if mocap_hz else math.inf
        self.truth_period = tick_hz / truth_hz if truth_hz else math.inf
        self.next_mocap = float(ticks) if mocap_hz else math.inf
        self.next_truth = float(ticks) if truth_hz else math.inf

    def next_stop(self, ticks: int, target: int) -> int:
        """Return the tick the physics steps to next: the next commander tick, event or ``target``."""
        nxt = min(target, (ticks // self.commander_ticks + 1) * self.commander_ticks)
        for at in (self.next_mocap, self.next_truth):
            if at != math.inf:
                nxt = min(nxt, int(math.ceil(at)))
        return nxt

    def mocap_due(self, ticks: int) -> bool:
        """True (once) when a mocap frame falls due at ``ticks``."""
        if ticks >= self.next_mocap:
            self.next_mocap += self.mocap_period
            return True
        return False

    def truth_due(self, ticks: int) -> bool:
        """True (once) when a truth-log row falls due at ``ticks``."""
        if ticks >= self.next_truth:
            self.next_truth += self.truth_period
            return True
        return False
