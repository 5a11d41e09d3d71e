"""The live progress line of `hil fly` on stderr, with the tracking error.

On a terminal it redraws one line in place (at most 10 times a second); in a
pipe or a CI log it prints a plain line about once a second, so logs stay
readable and a parent process can follow the flight line by line.
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

BAR_WIDTH = 24  # characters
TTY_REDRAW_S = 0.1  # s between redraws on a terminal
LINE_EVERY_S = 1.0  # s between plain lines otherwise


class Progress:
    """Tracks replay progress and the 3-D tracking error (m); draws it on ``stream``."""

    def __init__(self, duration_s: float, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.duration_s = duration_s
        self._sum_sq = 0.0
        self._n = 0
        self._last_draw = -math.inf
        self._drawn = False

    @property
    def rms_m(self) -> float:
        """Return the RMS tracking error so far (m)."""
        return math.sqrt(self._sum_sq / self._n) if self._n else 0.0

    def update(self, k: int, n: int, err_m: float) -> None:
        """Record setpoint ``k`` of ``n`` sent with tracking error ``err_m`` (m); redraw if due."""
        self._sum_sq += err_m * err_m
        self._n += 1
        now = time.monotonic()
        final = k >= n
        if not final and now - self._last_draw < (TTY_REDRAW_S if self.tty else LINE_EVERY_S):
            return
        self._last_draw = now
        frac = k / n if n else 1.0
        filled = int(round(frac * BAR_WIDTH))
        text = (f"fly: replay {frac * 100:5.1f}% [{'#' * filled}{'-' * (BAR_WIDTH - filled)}] "
                f"{frac * self.duration_s:5.2f}/{self.duration_s:.2f} s  "
                f"err {err_m * 1000:6.1f} mm  rms {self.rms_m * 1000:6.1f} mm")
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
            self._drawn = not final
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def line(self, text: str) -> None:
        """Print a log line without breaking the bar (a terminal's bar is ended first)."""
        if self.tty and self._drawn:
            self.stream.write("\n")
            self._drawn = False
        self.stream.write(text + "\n")
        self.stream.flush()
