"""What `hil live` writes as it flies: flight.csv rows at the ankle's capture instants, latency.csv per sample.

flight.csv scores the vehicle against the ankle at the same instant: the
row of a sample is at its capture time (session clock), ``ref`` the ankle
placed in the lab as the camera saw it, ``x,y,z`` the vehicle at that
instant, interpolated between two vehicle telemetry samples once the later
one has arrived (so rows are written a telemetry period late, never guessed).

latency.csv: one row per sample received, in microseconds per stage of the
pipeline (receive -> dequeued by the session -> gates and filter -> rule and placement -> guard -> sent),
the source's own capture-to-receive latency, and ``runq_us``: how much of the
sample's time the kernel kept the session's thread runnable but off a CPU
(/proc/thread-self/schedstat, from the wait for the sample to its send). On a
busy machine the tail is that wait, not the pipeline: the summary gives both.
"""

from __future__ import annotations

import threading
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from firmware_model.wire.frames import Vec3

LATENCY_CSV = "latency.csv"
HISTORY_S = 2.0  # s of vehicle telemetry kept to pair with ankle rows (source latency is far less)
LATENCY_COLUMNS = ("frame", "accepted", "reason", "source_ms", "queue_us", "filter_us", "rule_us", "guard_us",
                   "send_us", "total_us", "runq_us")




class FlightRows:
    """Pairs each ankle row (capture instant) with the vehicle's position there; the RunWriter gets them in order."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self._pending: deque[tuple[float, Vec3]] = deque()
        self._history: deque[tuple[float, Vec3]] = deque()  # (session s, m) of the last HISTORY_S of telemetry
        self._lock = threading.Lock()
        self._t_last = -float("inf")
        self.t0: float | None = None  # session s of the first row: flight.csv t counts from it

    def ankle(self, t: float, ref: Vec3) -> None:
        """Queue the placed ankle ``ref`` (m) captured at session time ``t`` (s)."""
        with self._lock:
            if t > self._t_last:
                self._pending.append((t, ref))
                self._t_last = t
                self._drain()

    def vehicle(self, t: float, pos: Vec3) -> None:
        """Feed a vehicle position (m) at session time ``t`` (s); writes every queued row it covers."""
        with self._lock:
            h = self._history
            if h and t <= h[-1][0]:
                return
            h.append((t, pos))
            while h and t - h[0][0] > HISTORY_S:
                h.popleft()
            self._drain()

    def _drain(self) -> None:
        h = self._history
        while self._pending and h and self._pending[0][0] <= h[-1][0]:
            tr, ref = self._pending.popleft()
            if tr < h[0][0]:
                continue  # captured before the vehicle history kept: nothing to pair it with
            k = next(i for i in range(len(h)) if h[i][0] >= tr)
            (ta, pa), (tb, pb) = h[max(k - 1, 0)], h[k]
            u = 0.0 if tb <= ta else (tr - ta) / (tb - ta)
            meas = tuple(pa[i] + (pb[i] - pa[i]) * u for i in range(3))
            if self.t0 is None:
                self.t0 = tr
            self.writer.add(tr - self.t0, ref, meas)


class LatencyLog:
    """latency.csv, kept in memory too for the metrics' percentiles."""

    def __init__(self, directory: Path) -> None:
        self._fh = open(directory / LATENCY_CSV, "w", encoding="utf-8")
        self._fh.write(",".join(LATENCY_COLUMNS) + "\n")
        self.rows: list[tuple[float, float, float]] = []  # (source ms, total us, run-queue us) of accepted samples

    def add(self, frame: int, accepted: bool, reason: str | None, source_ms: float,
            stages_s: tuple[float, ...], runq_s: float = 0.0) -> None:
        """Record one sample: ``stages_s`` the monotonic instants received, dequeued, filtered, ruled, guarded, sent;
        ``runq_s`` the session thread's run-queue wait over them (s)."""
        us = [(b - a) * 1e6 for a, b in zip(stages_s, stages_s[1:], strict=False)]
        total = (stages_s[-1] - stages_s[0]) * 1e6
        runq = min(max(runq_s * 1e6, 0.0), total)  # read from its wait's start: never more than the sample took
        cols = us + [0.0] * (5 - len(us))  # a rejected sample stops after the filter: the later stages took 0
        self._fh.write(f"{frame},{int(accepted)},{reason or ''},{source_ms:.3f},"
                       + ",".join(f"{v:.1f}" for v in cols) + f",{total:.1f},{runq:.1f}\n")
        if accepted:
            self.rows.append((source_ms, total, runq))

    def close(self) -> None:
        """Close the file."""
        if not self._fh.closed:
            self._fh.close()

    def summary(self) -> dict[str, Any]:
        """Return metrics.json ``live.latency``: p50/p99/max of the pipeline (us) and the source (ms)."""
        if not self.rows:
            return {"samples": 0}
        a = np.asarray(self.rows)

        def pct(col: np.ndarray, nd: int) -> dict[str, float]:
            return {"p50": round(float(np.percentile(col, 50)), nd), "p99": round(float(np.percentile(col, 99)), nd),
                    "max": round(float(col.max()), nd)}

        return {"samples": int(a.shape[0]), "pose_to_setpoint_us": pct(a[:, 1], 1),
                "on_cpu_us": pct(a[:, 1] - a[:, 2], 1), "run_queue_us": pct(a[:, 2], 1), "source_ms": pct(a[:, 0], 2)}
