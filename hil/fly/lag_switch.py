"""The paper's proposal, online: a windowed DTW lag monitor that switches the controller (`hil fly --lag-switch`).

The paper (Sec. V) concludes that "DTW helps offer a way to indicate when
phase lag may increase beyond a desired threshold; this could be used as the
means to switch the controller employed by the robot". During the replay,
every ``EVERY_S`` the monitor aligns the last ``WINDOW_S`` of reference and
measured position per axis with DTW (`hil.scoring.dtw.dtw_path`, the paper's cost)
and takes the lag as the median index offset along the warping path (j - i,
positive = response late) times the frame spacing. Axes that hardly move in
the window (< ``MIN_MOTION_M`` peak to peak) carry no lag information and are
skipped. When the larger axis lag exceeds the threshold, the next controller
of the candidate list takes over (on the emulated vehicle through its
CF_CONTROLLER parameter over PARAM_SET, in flight, as the firmware's
stabilizer.controller); then the monitor waits a full window before judging
the new controller, and never switches back (no flapping). Every switch is an
event (time, lags, DTW distances, from, to) logged, written to metrics.json
``lag_switch`` and shown in report.md.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

# imported here, before the flight: a first import inside the 30 Hz loop (dtaidistance, numba kernels) stalls the
# setpoint stream long enough for the vehicle's offboard-loss failsafe at --speed 3
from firmware_model.options import Controller
from hil.scoring.dtw import dtw_distance, dtw_path
from trajectories.errors import FlightAborted

if TYPE_CHECKING:
    from hil.vehicle.client import MavlinkClient

WINDOW_S = 3.0  # s of history aligned: about two kick cycles
EVERY_S = 0.5  # s between estimates
MIN_MOTION_M = 0.005  # m peak to peak in the window: below, an axis has no lag to measure
# the order of takeover: the paper's nonlinear controller first (it "minimized the DTW distance in both
# axes" in most physical trials), then lee, then pid; the flying controller is skipped
SWITCH_ORDER = ("mellinger", "lee", "pid")
PARAM = "CF_CONTROLLER"  # the emulated vehicle's controller parameter (firmware_model.px4.core)


@dataclass(frozen=True)
class SwitchEvent:
    """One controller switch."""

    t: float  # s, replay time (flight.csv t)
    lag_x: float | None  # s, windowed DTW lag (None: axis did not move)
    lag_z: float | None  # s
    dtw_x: float  # m, DTW distance of the window
    dtw_z: float  # m
    from_controller: str
    to_controller: str


def dtw_lag(ref: np.ndarray, meas: np.ndarray, dt: float) -> float:
    """Return the lag (s) of ``meas`` behind ``ref``: the median of j - i along their DTW path, times ``dt``."""
    path = dtw_path(ref, meas)
    return float(np.median(path[:, 1] - path[:, 0])) * dt


class LagMonitor:
    """Windowed DTW lag of a running replay; `add` says when to switch and to which controller."""

    def __init__(self, threshold_s: float, current: str, candidates: Sequence[str], fps: float,
                 window_s: float = WINDOW_S, every_s: float = EVERY_S) -> None:
        self.threshold_s = float(threshold_s)
        self.current = current
        self._next = [c for c in candidates if c != current]
        self.dt = 1.0 / float(fps)
        self.window_s, self.every_s = window_s, every_s
        n = max(8, int(round(window_s * fps)))
        self._t: deque[float] = deque(maxlen=n)
        self._ref: deque[tuple[float, float]] = deque(maxlen=n)
        self._meas: deque[tuple[float, float]] = deque(maxlen=n)
        self._last_check = -1e9
        self._quiet_until = -1e9
        self.events: list[SwitchEvent] = []
        self.failures: list[str] = []  # PARAM_SETs the vehicle did not confirm
        self.estimates: list[tuple[float, float | None, float | None]] = []  # (t, lag x, lag z)

    def add(self, t: float, ref: Sequence[float], meas: Sequence[float]) -> SwitchEvent | None:
        """Record one sample (replay s, lab m); return the switch to make now, or None."""
        self._t.append(float(t))
        self._ref.append((float(ref[0]), float(ref[2])))
        self._meas.append((float(meas[0]), float(meas[2])))
        full = len(self._t) == self._t.maxlen
        if not full or t - self._last_check < self.every_s or t < self._quiet_until:
            return None
        self._last_check = t
        r = np.asarray(self._ref)
        m = np.asarray(self._meas)
        lags: list[float | None] = []
        dtws: list[float] = []
        for k in range(2):
            dtws.append(dtw_distance(r[:, k], m[:, k]))
            lags.append(dtw_lag(r[:, k], m[:, k], self.dt) if np.ptp(r[:, k]) >= MIN_MOTION_M else None)
        self.estimates.append((t, lags[0], lags[1]))
        worst = max((v for v in lags if v is not None), default=None)
        if worst is None or worst <= self.threshold_s or not self._next:
            return None
        ev = SwitchEvent(t, lags[0], lags[1], dtws[0], dtws[1], self.current, self._next.pop(0))
        self.current = ev.to_controller
        self.events.append(ev)
        self._quiet_until = t + self.window_s  # judge the new controller on its own window
        return ev

    def feed(self, t: float, ref: Sequence[float], meas: Sequence[float], client: MavlinkClient,
             log: Callable[[str], None]) -> None:
        """`add` a sample; on a switch, log it and set the vehicle's CF_CONTROLLER over PARAM_SET.

        The PARAM_SET handshake (echo, retries) runs in a thread: the 30 Hz setpoint stream must not
        wait for it (at --speed 5 a 0.2 s wait is a second of vehicle time: offboard lost).
        """
        ev = self.add(t, ref, meas)
        if ev is None:
            return
        log(describe(ev))

        def switch() -> None:
            try:
                # CF_CONTROLLER counts the controllers in registry order, the order of the Controller enum
                client.set_param(PARAM, float(list(Controller).index(Controller(ev.to_controller))))
            except FlightAborted as exc:
                self.failures.append(f"t={ev.t:.2f} s {ev.to_controller}: {exc}")
                log(f"fly: lag switch to {ev.to_controller} failed: {exc}")

        threading.Thread(target=switch, name="lag-switch", daemon=True).start()

    def as_metrics(self) -> dict[str, Any]:
        """Return metrics.json ``lag_switch``."""
        lags = [max(v for v in (lx, lz) if v is not None) for _, lx, lz in self.estimates
                if lx is not None or lz is not None]
        return {"threshold_s": self.threshold_s, "window_s": self.window_s, "controller_at_end": self.current,
                "estimates": len(self.estimates), "max_lag_s": max(lags) if lags else None,
                "failed": list(self.failures),
                "switches": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(e).items()}
                             for e in self.events]}


def describe(ev: SwitchEvent) -> str:
    """Return the log line of a switch."""
    def f(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3f} s"

    return (f"fly: lag switch at t={ev.t:.2f} s: DTW lag x {f(ev.lag_x)}, z {f(ev.lag_z)} "
            f"(DTW {ev.dtw_x:.3f} / {ev.dtw_z:.3f} m over the window): {ev.from_controller} -> {ev.to_controller}")
