"""The host's clock and deadlines: following a sped-up vehicle, absolute deadlines, jitter figures, URLs."""

from __future__ import annotations

import hashlib
import os
import threading
import time

import pytest

from firmware_model.wire.vehicle_url import serial_device
from hil.session.scheduler import RunQueueWait, Scheduler, SessionClock, jitter_stats

pytestmark = pytest.mark.unit


def _feed(clock: SessionClock, rate: float, seconds: float, hz: float = 100.0) -> float:
    """Feed vehicle timestamps running ``rate`` times real time for ``seconds`` of host time; return the last wall."""
    w0 = time.monotonic() - seconds
    wall = w0
    for k in range(int(seconds * hz) + 1):
        wall = w0 + k / hz
        clock.observe(wall, int(round((10.0 + (wall - w0) * rate) * 1000.0)))
    return wall


def test_a_sped_up_vehicle_clock_is_followed():
    clock = SessionClock(nominal_rate=1.0)  # the host was not told: it measures
    last = _feed(clock, rate=5.0, seconds=1.0)
    assert clock.rate_known()
    clock.start()
    assert clock.follow and clock.measured_rate() == pytest.approx(5.0, rel=0.01)
    # between telemetry samples the session time runs at the vehicle's rate
    assert clock.at(last + 0.1) - clock.at(last) == pytest.approx(0.5, rel=0.02)


def test_a_real_time_vehicle_is_paced_by_the_host_clock():
    clock = SessionClock(nominal_rate=1.0)
    last = _feed(clock, rate=1.0, seconds=1.0)
    clock.start()
    assert not clock.follow
    # one anchor, then host time: 50 ms of host time is 50 ms of session time, wherever it is read
    for w in (last, last + 1.0, last + 30.0):
        assert clock.at(w + 0.05) - clock.at(w) == pytest.approx(0.05, abs=1e-9)
    a = clock.now()
    assert clock.now() >= a  # never decreases


def test_deadlines_are_absolute_so_lateness_does_not_accumulate():
    clock = SessionClock(nominal_rate=1.0)
    _feed(clock, rate=1.0, seconds=0.5)
    clock.start()
    sched = Scheduler(clock)
    t0 = clock.now() + 0.01
    n, period, stall = 20, 0.01, 5
    deadlines = []
    for k in range(n):
        deadline = sched.wait_until(t0 + k * period)
        deadlines.append(deadline)
        sched.sent(deadline)
        if k == stall:
            time.sleep(0.05)  # a late wake-up of five periods, as a loaded host gives one
    # a sleep(period) loop would shift every later send by the stall; here every deadline stays on the
    # absolute grid, so the sends after the stall catch up instead of inheriting its lateness
    steps = [b - a for a, b in zip(deadlines, deadlines[1:])]
    assert steps == pytest.approx([period] * (n - 1), abs=1e-9)
    assert all(late >= 0.0 for late in sched.lateness_s)
    assert sched.lateness_s[stall + 1] >= 0.03  # the stall shows as lateness of the next send, not as a shift


def test_wait_returns_none_when_stopped():
    clock = SessionClock(nominal_rate=1.0)
    _feed(clock, rate=1.0, seconds=0.5)
    clock.start()
    assert Scheduler(clock, should_stop=lambda: True).wait_until(clock.now() + 10.0) is None


def test_jitter_stats_are_absolute_milliseconds():
    stats = jitter_stats([0.0001 * k for k in range(101)])
    assert stats.n == 101
    assert stats.p50_ms == pytest.approx(5.0) and stats.max_ms == pytest.approx(10.0)
    assert stats.as_metrics() == {"p50": 5.0, "p99": 9.9, "max": 10.0}
    assert jitter_stats([]).n == 0


@pytest.mark.parametrize("url, device, baud", [
    ("serial:/dev/ttyACM0:921600", "/dev/ttyACM0", 921600),
    ("serial:///dev/ttyUSB0:57600", "/dev/ttyUSB0", 57600),
    ("serial:/dev/ttyACM0", "/dev/ttyACM0", 921600),
    ("udpin:0.0.0.0:14540", "udpin:0.0.0.0:14540", 921600),
])
def test_serial_urls_become_a_device_and_a_baud_rate(url, device, baud):
    assert serial_device(url) == (device, baud)


@pytest.mark.skipif(not os.path.exists("/proc/thread-self/schedstat"), reason="Linux schedstat only")
def test_run_queue_wait_counts_the_time_a_thread_is_kept_off_the_cpu():
    # the monitor's excuse for a busy machine (safety.monitor): a thread that shares its one CPU with another
    # busy thread waits for it a good part of the time, and the kernel's run-queue clock says so
    cpu = min(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    stop = threading.Event()
    data = bytes(1 << 22)

    def hog() -> None:
        os.sched_setaffinity(0, {cpu})  # this thread only (Linux: 0 is the calling thread)
        while not stop.is_set():
            hashlib.sha256(data).digest()  # releases the GIL: competes for the CPU, not for the interpreter

    waited = RunQueueWait()
    os.sched_setaffinity(0, {cpu})
    try:
        thread = threading.Thread(target=hog, daemon=True)
        thread.start()
        w0, end = waited(), time.monotonic() + 0.4
        while time.monotonic() < end:
            pass
        shared = waited() - w0
    finally:
        stop.set()
        thread.join()
        os.sched_setaffinity(0, before)
    assert shared > 0.05, f"waited only {shared:.3f} s of 0.4 s on a shared CPU"
