"""Absolute-deadline scheduling on the session clock, and the send-jitter it achieves.

Setpoint k is due at t0 + t_k: each wait targets an
absolute deadline, so sleeping late once does not push every later setpoint
(a ``sleep(1/fps)`` loop accumulates its overshoot; ``bench/bench_fly.py``
shows the difference).

The session clock is the vehicle's clock in seconds (``time_boot_ms / 1000``
of its telemetry). At real time it advances with the host's monotonic clock
from one anchor (best jitter). When the vehicle runs faster than real time
(``--speed S`` or an emulator started sped up), the clock follows the
vehicle: each telemetry timestamp re-anchors it and the rate is measured
over the last seconds of telemetry, so a sped-up session keeps its shape,
only sooner. Setpoints are scheduled on that extrapolation (`at`, `now`);
ages are measured on what was observed of the vehicle (`observed_at`).
"""

from __future__ import annotations

import math
import os
import threading
import time
import weakref
from collections import deque
from dataclasses import dataclass
from typing import Callable

MAX_SLEEP_S = 0.02  # s: longest single sleep, so re-anchoring and stop requests take effect quickly
# s: the last stretch before a deadline is spun, not slept: a sleep overshoots by the kernel's timer slack and
# wake-up latency (0.05-0.1 ms idle, ms under load); at 30 Hz a 2 ms spin costs ~6 % of a core
# (bench/bench_fly.py measures both). The spin yields the GIL every turn (sleep(0)), so the receive thread runs,
# except for the last HOLD_S: sleep(0) is a system call at which a loaded machine's scheduler may switch the
# process out for a whole time slice (measured at load 1.8: p50 lateness 0.057 ms with sleep(0) to the end,
# 0.001 ms with a pure spin), and holding the GIL that long delays the receive thread by at most HOLD_S.
SPIN_S = 0.002
HOLD_S = 0.00025
RATE_WINDOW_S = 2.0  # s of wall time over which the vehicle's clock rate is measured
RATE_MIN_SPAN_S = 0.3  # s of wall time before a measured rate replaces the nominal one
FOLLOW_TOLERANCE = 0.05  # a vehicle clock off real time by more than this fraction is followed


class SessionClock:
    """The session clock: vehicle seconds, from host time (real time) or following the vehicle.

    Feed it ``observe(monotonic_s, time_boot_ms)`` from the receive thread
    for every vehicle message that carries ``time_boot_ms``.
    """

    def __init__(self, nominal_rate: float = 1.0) -> None:
        self.nominal_rate = float(nominal_rate)  # vehicle seconds per host second, as asked (--speed)
        self.follow = nominal_rate != 1.0  # follow the vehicle's telemetry, else run on host time
        self._lock = threading.Lock()
        self._samples: deque[tuple[float, float]] = deque()  # (monotonic s, vehicle s)
        self._anchor: tuple[float, float] | None = None  # (monotonic s, vehicle s) for real-time mode
        self._last_out = -math.inf

    def observe(self, wall: float, time_boot_ms: int) -> None:
        """Record that the vehicle's clock read ``time_boot_ms`` at host time ``wall`` (monotonic s)."""
        vt = time_boot_ms / 1000.0
        with self._lock:
            if self._samples and vt < self._samples[-1][1]:
                if vt < self._samples[-1][1] - 1.0:  # the vehicle rebooted: start over
                    self._samples.clear()
                else:
                    return  # reordered datagram
            self._samples.append((wall, vt))
            while self._samples and wall - self._samples[0][0] > RATE_WINDOW_S:
                self._samples.popleft()

    @property
    def synced(self) -> bool:
        """True once at least one vehicle timestamp arrived."""
        return bool(self._samples)

    def rate_known(self) -> bool:
        """True once the telemetry spans enough host time to measure the vehicle's clock rate."""
        with self._lock:
            return len(self._samples) >= 2 and self._samples[-1][0] - self._samples[0][0] >= RATE_MIN_SPAN_S

    def measured_rate(self) -> float:
        """Return the vehicle's clock rate (vehicle s per host s) over the last window, or the nominal one."""
        with self._lock:
            if len(self._samples) >= 2:
                (w0, v0), (w1, v1) = self._samples[0], self._samples[-1]
                if w1 - w0 >= RATE_MIN_SPAN_S and v1 > v0:
                    return (v1 - v0) / (w1 - w0)
        return self.nominal_rate

    def start(self) -> None:
        """Fix the mode: follow the vehicle if it runs off real time, else anchor to host time."""
        rate = self.measured_rate()
        self.follow = self.nominal_rate != 1.0 or abs(rate - 1.0) > FOLLOW_TOLERANCE
        with self._lock:
            if self._samples:
                w, v = self._samples[-1]
                self._anchor = (w, v)
            else:
                self._anchor = (time.monotonic(), 0.0)

    def rate(self) -> float:
        """Return the current vehicle-seconds-per-host-second rate used for waiting."""
        return self.measured_rate() if self.follow else 1.0

    def at(self, wall: float) -> float:
        """Return the session time (vehicle s) at host monotonic time ``wall`` (past or present)."""
        if self.follow or self._anchor is None:
            rate = self.measured_rate()
            with self._lock:
                if not self._samples:
                    return 0.0
                w, v = self._samples[-1]
            return v + (wall - w) * rate
        w, v = self._anchor
        return v + (wall - w)

    def observed_at(self, wall: float) -> float:
        """Return the vehicle time (s) last observed, carried on to host time ``wall`` at most at real time.

        Ages are measured on this clock, not on `at` (the failsafe timeouts, the phase bounds, the
        preflight's "estimate arriving"). While telemetry arrives it is the vehicle's own clock, so an
        emulator that is sped up but starved of CPU, whose clock stands still while it is not heard,
        does not age its estimate at 5x the host's time. While nothing arrives it still runs, at real
        time (or at the vehicle's slower rate), so a dead link still times out, in the host seconds a
        real vehicle's does. Between samples it may step back by a link latency jitter; ages allow that.
        """
        rate = min(self.rate(), 1.0)
        with self._lock:
            if not self._samples:
                return 0.0 if self._anchor is None else self._anchor[1] + (wall - self._anchor[0]) * rate
            w, v = self._samples[-1]
        return v + (wall - w) * rate

    def observed(self) -> float:
        """Return `observed_at` now (vehicle s)."""
        return self.observed_at(time.monotonic())

    def now(self) -> float:
        """Return the session time now (vehicle s); never decreases between calls."""
        out = self.at(time.monotonic())
        with self._lock:
            out = max(out, self._last_out)
            self._last_out = out
        return out

    def wall_of(self, t: float) -> float:
        """Return the host monotonic time at which session time ``t`` is expected."""
        wall = time.monotonic()
        return wall + (t - self.at(wall)) / self.rate()


class RunQueueWait:
    """The seconds the creating thread has spent runnable but waiting for a CPU, as the kernel counts them.

    Linux's /proc/thread-self/schedstat (fields: time on a CPU, time waiting on a run queue, timeslices; ns):
    the second field grows only when the machine has no core for this thread. The runtime monitor excuses
    that time from its estimate and link ages (`safety.monitor`): a host kept off the CPU has read nothing,
    so silence it did not hear is not the vehicle's. Reading costs one pread (~2 us). Where the file does not
    exist (not Linux, schedstats off) it reads 0 forever and every second counts, as before.
    """

    def __init__(self) -> None:
        try:
            self._fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError:
            self._fd = None
        else:
            weakref.finalize(self, os.close, self._fd)

    def __call__(self) -> float:
        """Return the cumulative run-queue wait (s) of the thread that created this reader."""
        if self._fd is None:
            return 0.0
        try:
            return int(os.pread(self._fd, 96, 0).split()[1]) / 1e9
        except (OSError, IndexError, ValueError):
            return 0.0


@dataclass(frozen=True)
class JitterStats:
    """Send lateness against absolute deadlines (host time, ms)."""

    n: int
    p50_ms: float
    p99_ms: float
    max_ms: float

    def as_metrics(self) -> dict[str, float]:
        """Return the metrics.json ``send_jitter_ms`` object."""
        return {"p50": round(self.p50_ms, 4), "p99": round(self.p99_ms, 4), "max": round(self.max_ms, 4)}


def jitter_stats(late_s: list[float]) -> JitterStats:
    """Return p50/p99/max of lateness samples given in seconds."""
    if not late_s:
        return JitterStats(0, 0.0, 0.0, 0.0)
    xs = sorted(abs(v) * 1000.0 for v in late_s)

    def q(p: float) -> float:
        i = p * (len(xs) - 1)
        lo = int(math.floor(i))
        hi = min(lo + 1, len(xs) - 1)
        return xs[lo] + (xs[hi] - xs[lo]) * (i - lo)

    return JitterStats(len(xs), q(0.5), q(0.99), xs[-1])


class Scheduler:
    """Waits for absolute session-time deadlines and records how late each send was."""

    def __init__(self, clock: SessionClock, should_stop: Callable[[], bool] = lambda: False,
                 spin_s: float = SPIN_S) -> None:
        self.clock = clock
        self.should_stop = should_stop
        self.spin_s = spin_s  # s before each deadline spent spinning (0: sleep only)
        self.lateness_s: list[float] = []  # host s, send instant minus its deadline

    def wait_until(self, t: float, spin: bool = True) -> float | None:
        """Wait until session time ``t``; return its host deadline (monotonic s), or None if stopped.

        Sleeps in slices of at most MAX_SLEEP_S, re-reading the clock, so a
        re-anchored vehicle clock or a stop request takes effect quickly,
        until ``spin_s`` before the deadline; then spins on the monotonic
        clock, yielding the GIL each turn (``time.sleep(0)``) so the receive
        thread is not starved, the last ``HOLD_S`` without yielding, and
        returns at the deadline itself. ``spin=False`` returns where the spin
        would start instead (the session packs its frame there: only sendto then
        follows the spin; packing takes ~0.25 ms at 30 Hz, caches cold). A target of
        its own ``spin_s`` earlier would not do: the last short sleeps before it
        overshoot by up to 1.5 ms (seen idle), and the spin would be gone.
        """
        while True:
            if self.should_stop():
                return None
            deadline = self.clock.wall_of(t)
            left = deadline - time.monotonic()
            if left <= 0.0:
                return deadline
            if left > self.spin_s:
                time.sleep(min(left - self.spin_s, MAX_SLEEP_S))
                continue
            if not spin:
                return deadline
            hold = deadline - HOLD_S
            while time.monotonic() < hold:
                time.sleep(0)
            while time.monotonic() < deadline:
                pass
            return deadline

    def sent(self, deadline: float) -> float:
        """Record a send that has just completed for ``deadline``; return its lateness (s)."""
        late = time.monotonic() - deadline
        self.lateness_s.append(late)
        return late

    def stats(self) -> JitterStats:
        """Return the jitter statistics so far."""
        return jitter_stats(self.lateness_s)
