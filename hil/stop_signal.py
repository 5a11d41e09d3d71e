"""Wait in a long-running command (bridge, router, view) until SIGINT or SIGTERM, with no lock in the handler.

A Python signal handler runs in the main thread between two bytecodes of whatever the main thread is doing.
A handler that calls ``threading.Event.set()`` takes the Event's lock, and the main thread holds that very lock
for a moment inside ``Event.wait()`` (``Condition._acquire_restore``, after each timeout): a signal landing there
waits for ever on a lock its own thread holds. (Seen: `hil bridge` did not stop on
SIGTERM; py-spy showed ``Event.set`` called from the handler inside ``Condition._acquire_restore``.)

Here the handler only appends to a list (one atomic step, no lock) and ``wait`` sleeps in short slices and
looks at the list: a stop is seen within ``POLL_S``. `hil fly`'s own handler (``hil.session.landing.Interrupts``)
follows the same rule.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Sequence
from types import FrameType
from typing import Any

POLL_S = 0.05  # s: how soon a waiting command sees its signal
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignal:
    """Signals that stop a command: ``install()`` them, ``wait(timeout)`` for one, ``restore()`` the old handlers.

    Also a context manager (install on enter, restore on exit). ``received`` lists the signals' names in order.
    """

    def __init__(self, signals: Sequence[signal.Signals] = STOP_SIGNALS) -> None:
        self.signals = tuple(signals)
        self.received: list[str] = []
        self._previous: dict[signal.Signals, Any] = {}

    def handle(self, signum: int, frame: FrameType | None = None) -> None:  # noqa: ARG002 (handler signature)
        """The signal handler: record the signal (a list append; no lock, so safe at any point of the main thread)."""
        self.received.append(signal.Signals(signum).name)

    def install(self) -> StopSignal:
        """Handle ``signals`` from now on (the main thread only, as ``signal.signal``); return self."""
        for sig in self.signals:
            previous = signal.signal(sig, self.handle)
            self._previous.setdefault(sig, previous)
        return self

    def default(self) -> StopSignal:
        """Give ``signals`` their default action (the process dies) until ``install``, e.g. around a C call
        that holds the GIL and so would never let a Python handler run; ``restore`` undoes it too."""
        for sig in self.signals:
            previous = signal.signal(sig, signal.SIG_DFL)
            self._previous.setdefault(sig, previous)
        return self

    def restore(self) -> None:
        """Put back the handlers ``install`` replaced (idempotent)."""
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def wait(self, timeout: float | None = None) -> bool:
        """Return True as soon as a signal has been received, False when ``timeout`` seconds pass first."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self.received:
            left = POLL_S if deadline is None else min(POLL_S, deadline - time.monotonic())
            if left <= 0.0:
                return False
            time.sleep(left)
        return True

    def __enter__(self) -> StopSignal:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.restore()
