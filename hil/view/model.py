"""What the view shows, kept apart from how: every hil.fly.tap record, and the numbers derived from them.

The model is a hil.fly.tap sink (thread-safe, append-only per topic); each open
browser page keeps its own read position (``since``), so several tabs, and
a tab opened late, all see the whole session. ``status`` derives the health
figures (link and mocap age and rate, armed/mode, failsafes) and the
tracking figures so far (error and lag per axis from the flight.csv rows).
Ages are against the host clock while live and against the last record in
a replay, so a replayed session shows the health it ended with.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from firmware_model.wire.frames import euler_zyx
from hil.scoring.metrics import lag

if TYPE_CHECKING:
    from hil.rundir.directory import Metrics

AXES3 = ("x", "y", "z")
RESULT_TOPIC = "/result"  # the run's scores once metrics.json is written (fly: after landing; a replay: at once)
RATE_WINDOW_S = 2.0  # s of host time over which message rates are counted
EVENTS_SHOWN = 12  # lines of the events panel (what fits below the lab box at 900 px)


@dataclass(frozen=True)
class AxisFigures:
    """Tracking of one axis so far (flight.csv rows): error and lag."""

    rms_mm: float | None  # mm, root mean square of ref - meas
    last_mm: float | None  # mm, the newest row's error
    lag_s: float | None  # s, hil.scoring.metrics.lag (+ = late), None before enough rows


@dataclass(frozen=True)
class Status:
    """The health and progress of the session at one instant."""

    phase: str  # the last phase event, "" before the first
    mode: str
    armed: bool
    landed_state: int | None
    heartbeat_age_s: float | None  # s since the last vehicle heartbeat (host clock)
    rx_hz: float  # vehicle telemetry messages per second (local position, attitude)
    vision_ok: bool | None  # SYS_STATUS vision position healthy
    mocap_age_s: float | None  # s since the last mocap state, None without mocap
    mocap_hz: float
    rows: int  # flight.csv rows so far
    axes: dict[str, AxisFigures]
    failsafes: list[str]
    events: list[str] = field(default_factory=list)
    ended: str | None = None  # the end event's text once the session is over
    phases_seen: tuple[str, ...] = ()  # the phases entered so far, in order
    phase_name: str = ""  # the phase's name (one of the /session record's "phases"), "" before the first
    attitude_deg: tuple[float, float, float] | None = None  # deg, roll/pitch/yaw (ZYX) of the newest z-up attitude
    battery_v: float | None = None  # V, SYS_STATUS.voltage_battery; None: not reported
    battery_remaining: int | None = None  # %, SYS_STATUS.battery_remaining; None: not reported
    result: dict[str, Any] | None = None  # the run's scores (``result_doc``) once they exist
    live: bool = True  # False in a replay: no link to the vehicle, ages are against the last record
    protocol: str | None = None  # `hil live`: the protocol phase and its rule ("acquisition (reward)"), else None
    kicks: int = 0  # `hil live`: kicks detected so far
    rewards: dict[str, int] = field(default_factory=dict)  # `hil live`: rewards so far by outcome (flown, lowered..)


def attitude_deg(q: list[float]) -> tuple[float, float, float]:
    """Return (roll, pitch, yaw) in degrees, ZYX, of a z-up/FLU attitude quaternion (w, x, y, z)."""
    roll, pitch, yaw = euler_zyx(*q)
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def result_doc(m: Metrics) -> dict[str, Any]:
    """Return the result record of a run (the view's result panel): its scores as metrics.json has them."""
    fly = m.extra.get("fly") or {}
    failsafe = m.safety.get("failsafe")
    return {"mse": dict(m.mse), "dtw": dict(m.dtw), "lag_s": dict(m.lag_s), "samples": m.samples,
            "duration_s": m.duration_s, "result": fly.get("result"),
            "failsafe": None if not failsafe else f"{failsafe.get('cause')} -> {failsafe.get('action')}"}


class ViewModel:
    """A hil.fly.tap sink for the view; ``live`` False for a replay (ages against the last record)."""

    def __init__(self, live: bool = True) -> None:
        self.live = live
        self._lock = threading.Lock()
        self._records: dict[str, list[tuple[int, dict[str, Any]]]] = {}
        self._last_ns = 0

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Keep one record."""
        with self._lock:
            self._records.setdefault(topic, []).append((wall_ns, doc))
            self._last_ns = max(self._last_ns, wall_ns)

    def close(self) -> None:
        """Nothing to release: the records stay for pages still open."""

    def since(self, topic: str, start: int) -> list[tuple[int, dict[str, Any]]]:
        """Return the records of ``topic`` from index ``start`` on."""
        with self._lock:
            return list(self._records.get(topic, ())[start:])

    def count(self, topic: str) -> int:
        """Return how many records ``topic`` has."""
        with self._lock:
            return len(self._records.get(topic, ()))

    def last(self, topic: str) -> tuple[int, dict[str, Any]] | None:
        """Return the newest record of ``topic``, or None."""
        with self._lock:
            recs = self._records.get(topic)
            return recs[-1] if recs else None

    def session(self) -> dict[str, Any] | None:
        """Return the /session record (labels, fence, reference), or None before it."""
        got = self.last("/session")
        return got[1] if got else None

    def now_ns(self) -> int:
        """Return the instant ages are measured at (host clock live, the last record in a replay)."""
        return time.time_ns() if self.live else self._last_ns

    def _age(self, topic: str, now: int) -> float | None:
        got = self.last(topic)
        return None if got is None else max(0.0, (now - got[0]) / 1e9)

    def _rate(self, topic: str, now: int) -> float:
        with self._lock:
            recs = self._records.get(topic, ())
            lo = now - int(RATE_WINDOW_S * 1e9)
            n = 0
            for wall, _ in reversed(recs):
                if wall < lo:
                    break
                n += 1
        return n / RATE_WINDOW_S

    def status(self) -> Status:
        """Return the Status now."""
        now = self.now_ns()
        hb = self.last("/vehicle/heartbeat")
        sys = self.last("/vehicle/sys_status")
        landed = self.last("/vehicle/landed_state")
        events = self.since("/events", 0)
        last_phase = next((d for _, d in reversed(events) if d["kind"] == "phase"), None)
        phase = last_phase["text"] if last_phase else ""
        att, result = self.last("/vehicle/attitude"), self.last(RESULT_TOPIC)
        battery = sys[1] if sys else {}
        ended = next((d["text"] for _, d in reversed(events) if d["kind"] == "end"), None)
        failsafes = [d["text"] for _, d in events if d["kind"] == "failsafe"]
        texts = [(wall, f"vehicle: {d['text']}") for wall, d in self.since("/vehicle/statustext", 0)]
        shown = [text for _, text in sorted([(wall, d["text"]) for wall, d in events if d["kind"] != "config"] + texts,
                                            key=lambda e: e[0])]  # the vehicle's texts where they happened
        mocap = self.count("/mocap/state") > 0
        live_phase = self.last("/live/phase")
        rewards: dict[str, int] = {}
        for _, d in self.since("/reward", 0):
            rewards[d["outcome"]] = rewards.get(d["outcome"], 0) + 1
        return Status(
            phase=phase, mode=hb[1]["mode"] if hb else "?", armed=bool(hb and hb[1]["armed"]),
            landed_state=landed[1]["landed_state"] if landed else None,
            heartbeat_age_s=self._age("/vehicle/heartbeat", now),
            rx_hz=self._rate("/vehicle/local_position", now),
            vision_ok=sys[1].get("vision_ok") if sys else None,
            mocap_age_s=self._age("/mocap/state", now) if mocap else None,
            mocap_hz=self._rate("/mocap/state", now) if mocap else 0.0,
            rows=self.count("/flight"), axes=self.tracking(), failsafes=failsafes,
            events=shown[-EVENTS_SHOWN:], ended=ended, phase_name=(last_phase or {}).get("phase") or "",
            phases_seen=tuple(d["phase"] for _, d in events if d["kind"] == "phase" and d.get("phase")),
            attitude_deg=attitude_deg(att[1]["q"]) if att else None,
            battery_v=battery.get("battery_v"), battery_remaining=battery.get("battery_remaining"),
            result=result[1] if result else None, live=self.live,
            protocol=f"{live_phase[1]['phase']} ({live_phase[1]['rule']})" if live_phase else None,
            kicks=self.count("/kick"), rewards=rewards)

    def tracking(self) -> dict[str, AxisFigures]:
        """Return the error and lag so far per axis, from the /flight rows."""
        rows = self.since("/flight", 0)
        out = {}
        if not rows:
            return {a: AxisFigures(None, None, None) for a in AXES3}
        t = np.array([d["t"] for _, d in rows])
        ref = np.array([d["ref"] for _, d in rows])
        meas = np.array([d["meas"] for _, d in rows])
        err = ref - meas
        for i, a in enumerate(AXES3):
            rms = float(np.sqrt(np.mean(err[:, i] ** 2))) * 1e3
            lg = lag(t, ref[:, i], meas[:, i]) if len(rows) >= 10 else None
            out[a] = AxisFigures(rms_mm=rms, last_mm=float(err[-1, i]) * 1e3, lag_s=lg)
        return out

