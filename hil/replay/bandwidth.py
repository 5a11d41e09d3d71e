"""Which kicks of a trial are beyond the vehicle's bandwidth, and at what size they will be flown (`hil check`).

A kick needs an acceleration that grows with the square of its frequency: a
sine of amplitude A at f needs A (2 pi f)^2. The feasible reference
(`safety.feasible`, what feedforward and learning fly, and the best position
mode can do) keeps within the vehicle's and the lab's acceleration, so a fast
kick is flown smaller: S7-T2's 2.3 Hz kicks would need ~10 m/s^2, above the
8 m/s^2 the limits allow, and are flown at ~40 % of their size, while
`hil check` passed them silently (its deviation limit judges the distance,
not the size of a kick).

Each axis is cut into ``WINDOW_S`` windows every ``HOP_S``; in each, the
strongest component of the ankle path (Hann window) is compared with the
feasible reference's at the same frequency. Windows where it is flown at
less than ``FLOWN_BELOW`` of its size, and the kick is at least
``MIN_AMPLITUDE_M``, are merged into episodes; each is one warning: the
frequency, the ankle's amplitude, the fraction flown, and the highest
frequency the acceleration limit allows at that amplitude. A warning, never
a refusal: the trial may still fly, smaller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.replay.delay import AXES, AXIS_INDEX

WINDOW_S = 4.0  # s per analysis window: two periods of a 0.5 Hz kick, 9 of the fastest (2.3 Hz)
HOP_S = 1.0  # s between window starts
FLOWN_BELOW = 0.8  # fraction of a kick's size below which it is reported (the feasible reference's rounding: ~0.95)
MIN_AMPLITUDE_M = 0.005  # m: smaller kicks are within the tracking error, not worth a warning


@dataclass(frozen=True)
class Attenuation:
    """A stretch of one axis whose kicks are flown smaller than the ankle's."""

    axis: str  # "x" or "z"
    t_start: float  # s, start of the first window of the stretch
    t_end: float  # s, end of its last window
    freq_hz: float  # Hz, the strongest component of the ankle path in the worst window
    ankle_m: float  # m, its amplitude (half peak-to-peak of a sine)
    flown: float  # fraction of ``ankle_m`` the feasible reference keeps at ``freq_hz``
    limit_hz: float  # Hz, the fastest sine of amplitude ``ankle_m`` the acceleration limit allows

    def message(self, trajectory: str) -> str:
        """Return the one-line warning (stderr)."""
        return (f"warning: {trajectory}: {self.axis} kicks of {self.freq_hz:.1f} Hz, {self.ankle_m * 1e3:.0f} mm "
                f"(t={self.t_start:.1f}-{self.t_end:.1f} s) are beyond the vehicle's bandwidth ({self.limit_hz:.1f} Hz "
                f"at that size): flown at {self.flown * 100:.0f} % of their size")

    def as_dict(self) -> dict[str, Any]:
        """Return the JSON-ready record (`hil check --json` ``bandwidth``)."""
        return {"axis": self.axis, "t_start_s": round(self.t_start, 3), "t_end_s": round(self.t_end, 3),
                "freq_hz": round(self.freq_hz, 3), "ankle_amplitude_m": round(self.ankle_m, 5),
                "flown_fraction": round(self.flown, 3), "bandwidth_hz": round(self.limit_hz, 3)}


def _window_peaks(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> list[tuple[float, float, float, float, float]]:
    """Return per window (t0, t1, freq Hz, amplitude of ``a`` m, amplitude of ``b`` there / of ``a``)."""
    dt = float(np.median(np.diff(t)))
    n_w = int(round(WINDOW_S / dt))
    hop = max(1, int(round(HOP_S / dt)))
    if a.shape[0] < n_w:
        n_w = a.shape[0]
    w = np.hanning(n_w)
    freqs = np.fft.rfftfreq(n_w, dt)
    lowest = 1.5 / (n_w * dt)  # below, the window holds under 1.5 periods: a drift, not a kick
    out = []
    for s in range(0, a.shape[0] - n_w + 1, hop):
        seg_a, seg_b = a[s:s + n_w], b[s:s + n_w]
        fa = np.fft.rfft((seg_a - seg_a.mean()) * w)
        fb = np.fft.rfft((seg_b - seg_b.mean()) * w)
        mag = np.abs(fa)
        mag[freqs < lowest] = 0.0
        k = int(np.argmax(mag))
        if mag[k] == 0.0:
            continue
        amp = 2.0 * float(mag[k]) / float(w.sum())
        out.append((float(t[s]), float(t[s + n_w - 1]), float(freqs[k]), amp, float(np.abs(fb[k]) / mag[k])))
    return out


def attenuations(t: np.ndarray, ankle: np.ndarray, feasible: np.ndarray, max_accel: float) -> list[Attenuation]:
    """Return the stretches of ``ankle`` (N, 3) m at ``t`` (N,) s that ``feasible`` (N, 3) m flies smaller.

    ``max_accel`` (m/s^2) gives each its bandwidth at its size: sqrt(max_accel / A) / (2 pi).
    """
    t = np.asarray(t, dtype=np.float64)
    out: list[Attenuation] = []
    if t.shape[0] < 8:
        return out
    for axis in AXES + (("y",) if np.ptp(np.asarray(ankle)[:, 1]) > 0.0 else ()):  # y: a 3D trajectory's
        k = AXIS_INDEX.get(axis, 1)
        peaks = _window_peaks(t, np.asarray(ankle)[:, k], np.asarray(feasible)[:, k])
        flagged = [p for p in peaks if p[3] >= MIN_AMPLITUDE_M and p[4] < FLOWN_BELOW]
        episodes: list[list[tuple[float, float, float, float, float]]] = []
        for p in flagged:
            if episodes and p[0] <= episodes[-1][-1][1]:  # overlaps the last window: the same stretch
                episodes[-1].append(p)
            else:
                episodes.append([p])
        for ep in episodes:
            worst = min(ep, key=lambda q: q[4])
            limit = math.sqrt(max_accel / worst[3]) / (2.0 * math.pi)
            out.append(Attenuation(axis, ep[0][0], ep[-1][1], worst[2], worst[3], worst[4], limit))
    return sorted(out, key=lambda a: a.t_start)
