"""hil.stop_signal: a stop signal landing at any point of the wait is seen, and never blocks the waiter.

The handler runs in the main thread wherever it happens to be. To land it at every point deterministically,
a trace function calls the handler on every line and call event the wait executes (stdlib frames included),
in a thread that must finish: a handler that takes a lock the interrupted code holds (``threading.Event.set``
inside ``Event.wait``, what `hil bridge` did) blocks that thread for ever, and the test fails on the join.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import pytest

from hil.stop_signal import StopSignal

pytestmark = pytest.mark.unit


def _land_the_handler_everywhere(wait, handler, join_s: float = 5.0) -> tuple[bool, int]:
    """Run ``wait()`` in a thread, calling ``handler`` at every traced event of it; return (finished, calls)
    once it finished or ``join_s`` passed."""
    calls = 0
    result: list[bool] = []

    def tracer(frame, event, arg):
        nonlocal calls
        if event in ("call", "line"):
            calls += 1
            sys.settrace(None)  # the handler itself is not traced
            try:
                handler(signal.SIGTERM, frame)
            finally:
                sys.settrace(tracer)
        return tracer

    def run():
        sys.settrace(tracer)
        try:
            result.append(wait())
        finally:
            sys.settrace(None)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    th.join(join_s)
    return not th.is_alive() and result == [True], calls


def test_a_signal_at_any_point_of_the_wait_is_seen_and_never_blocks():
    stop = StopSignal()
    finished, calls = _land_the_handler_everywhere(lambda: stop.wait(1.0), stop.handle)
    assert finished and calls > 0
    assert stop.received and set(stop.received) == {"SIGTERM"}


def test_the_event_pattern_it_replaces_blocks_under_the_same_harness():
    # the control: without it the test above could pass on a harness that never lands the handler inside a lock
    done = threading.Event()
    # (blocked for ever: a second shows it as well as five, and keeps the unit tier quick)
    finished, calls = _land_the_handler_everywhere(lambda: done.wait(0.2) or True, lambda *_: done.set(), join_s=1.0)
    assert not finished and calls > 0


def test_wait_times_out_without_a_signal_and_restore_puts_the_old_handlers_back():
    before = signal.getsignal(signal.SIGTERM)
    with StopSignal() as stop:
        assert signal.getsignal(signal.SIGTERM) == stop.handle
        t0 = time.monotonic()
        assert stop.wait(0.12) is False
        assert 0.1 <= time.monotonic() - t0 < 1.0
    assert signal.getsignal(signal.SIGTERM) == before


def test_a_real_signal_to_the_process_ends_the_wait():
    with StopSignal() as stop:
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
        assert stop.wait(5.0) is True
    assert stop.received == ["SIGTERM"]


def test_default_then_install_then_restore():
    before = signal.getsignal(signal.SIGINT)
    stop = StopSignal().default()
    assert signal.getsignal(signal.SIGINT) == signal.SIG_DFL
    stop.install()
    assert signal.getsignal(signal.SIGINT) == stop.handle
    stop.restore()
    assert signal.getsignal(signal.SIGINT) == before
