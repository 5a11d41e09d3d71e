"""The pose stream as `hil live` receives it: a zenoh subscriber handing each sample, stamped, to the session.

The info record is followed from the start (the fps, the units, the clock);
samples are subscribed only once the vehicle is live (``start``), so a
source that waits for a subscriber (`hil pose replay --wait-subscriber`)
starts its trial when the vehicle can follow it. A malformed payload is
counted and its first error kept (one line in the log), never raised on
zenoh's thread.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass

from hil.live.stream import PoseInfo, PoseSample, StreamState, decode_info, decode_sample, info_key


@dataclass(frozen=True)
class Received:
    """One sample and the host instant it arrived."""

    sample: PoseSample
    wall: float  # s, time.monotonic() in the subscriber's callback


class PoseFeed:
    """Subscribes to ``pose/<subject>/<keypoint>`` and its info; ``get`` returns the next Received or None."""

    def __init__(self, session, subject: str, keypoint: str) -> None:
        self.session = session
        self.key = f"pose/{subject}/{keypoint}"
        self._q: queue.Queue[Received] = queue.Queue()
        self._lock = threading.Lock()
        self.info: PoseInfo | None = None
        self.ended = threading.Event()  # an info record of state "end" arrived
        self.bad = 0
        self.first_error: str | None = None
        self._sub = None
        self._info_sub = session.declare_subscriber(info_key(subject), self._on_info)

    def _fault(self, message: str) -> None:
        with self._lock:
            self.bad += 1
            if self.first_error is None:
                self.first_error = message

    def _on_info(self, sample) -> None:
        try:
            info = decode_info(sample.payload.to_bytes(), str(sample.key_expr))
        except Exception as exc:  # a bad record must not kill zenoh's thread: counted, reported
            self._fault(str(exc))
            return
        self.info = info
        if info.state is StreamState.END:
            self.ended.set()

    def _on_sample(self, sample) -> None:
        wall = time.monotonic()
        try:
            s = decode_sample(sample.payload.to_bytes(), self.key)
        except Exception as exc:
            self._fault(str(exc))
            return
        self._q.put(Received(s, wall))

    def start(self) -> None:
        """Subscribe to the samples (idempotent)."""
        if self._sub is None:
            self._sub = self.session.declare_subscriber(self.key, self._on_sample)

    def get(self, timeout_s: float) -> Received | None:
        """Return the next sample received, waiting at most ``timeout_s``; None when none came."""
        try:
            return self._q.get(timeout=max(timeout_s, 0.0))
        except queue.Empty:
            return None

    def close(self) -> None:
        """Undeclare the subscribers (the session is the caller's)."""
        for sub in (self._sub, self._info_sub):
            if sub is not None:
                sub.undeclare()
        self._sub = self._info_sub = None
