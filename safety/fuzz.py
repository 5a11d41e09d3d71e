"""Adversarial setpoint streams for the guard, and the harness that counts what it does with them.

Shared by the hypothesis suite (tests/test_safety_fuzz.py, ~10^6 setpoints in a few seconds)
and the long run (`python -m bench fuzz`). A stream mixes ordinary values with the ones
a guard must survive: NaN, +-inf, subnormal (down to 5e-324), huge
(up to the largest double) positions, velocities and accelerations, and time steps that
are subnormal, zero, negative or astronomically long.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass

import numpy as np

from safety.guard import Guard
from safety.profile import LabProfile
from trajectories.errors import SafetyRefusal

_SPECIAL = np.array([
    math.nan, math.inf, -math.inf, 5e-324, -5e-324, 2.2e-308, 1e-200, 1e154, -1e154,
    1e200, -1e300, sys.float_info.max, -sys.float_info.max, 0.0, -0.0,
])
_T_SPECIAL = np.array([math.nan, math.inf, -math.inf, -1e300, 0.0])
_DT_SPECIAL = np.array([5e-324, 1e-320, 1e-162, 1e-15, 2e-15, 1e-9, 0.0, -1e-3, 1e300, sys.float_info.max / 4])


@dataclass(frozen=True)
class FuzzCounts:
    """What the guard did with a batch of generated setpoints."""

    setpoints: int  # generated and offered to the guard
    accepted: int  # returned as guarded setpoints
    refused: int  # refused with SafetyRefusal (non-finite value, time not increasing)
    nonfinite_outputs: int  # accepted setpoints carrying a NaN or inf anywhere (must be 0)
    crashes: int  # any other exception (must be 0)
    outside_fence: int  # accepted positions outside the fence minus the margin (must be 0)

    def __add__(self, other: "FuzzCounts") -> "FuzzCounts":
        return FuzzCounts(*(a + b for a, b in zip(self.__dict__.values(), other.__dict__.values(), strict=True)))


def stream(rng: np.random.Generator, n: int, p_special: float, p_dt_special: float, scale: float
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return (t (n,), pos (n, 3), vel (n, 3), acc (n, 3)) with special values mixed in."""
    vals = rng.normal(0.0, scale, size=(n, 9))
    mask = rng.random((n, 9)) < p_special
    vals[mask] = rng.choice(_SPECIAL, size=int(mask.sum()))
    dt = rng.exponential(0.03, size=n)
    dmask = rng.random(n) < p_dt_special
    dt[dmask] = rng.choice(_DT_SPECIAL, size=int(dmask.sum()))
    t = np.empty(n)
    now = 0.0
    for k, step in enumerate(dt.tolist()):  # at 1e300 s a 0.03 s step is absorbed (or overflows): take the next double
        nxt = now + step
        now = math.nextafter(now, math.inf) if step > 0.0 and (nxt == now or not math.isfinite(nxt)) else nxt
        t[k] = now
    tmask = rng.random(n) < p_special / 4
    t[tmask] = rng.choice(_T_SPECIAL, size=int(tmask.sum()))
    return t, vals[:, 0:3], vals[:, 3:6], vals[:, 6:9]


def run(profile: LabProfile, t: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> FuzzCounts:
    """Offer every row to one guard; return the counts.

    Runs of rows the guard must take (finite, time increasing) go through `Guard.apply_path`
    (identical to per-row `apply`, much faster); every other row goes through `Guard.apply`
    alone, which must refuse it with `SafetyRefusal` and nothing else.
    """
    guard = Guard(profile)
    lo, hi = np.array(guard.geofence.lo), np.array(guard.geofence.hi)
    finite = np.isfinite(t) & np.isfinite(pos).all(1) & np.isfinite(vel).all(1) & np.isfinite(acc).all(1)
    n = t.shape[0]
    accepted = refused = nonfinite = crashes = outside = 0
    last_t = -math.inf
    k = 0
    while k < n:
        j = k
        prev = last_t
        while j < n and finite[j] and t[j] > prev:  # the longest run the guard must accept
            prev = t[j]
            j += 1
        if j > k:
            try:
                out = guard.apply_path(t[k:j], pos[k:j], vel[k:j], acc[k:j])
            except Exception:  # noqa: BLE001 (counting crashes is the point)
                crashes += j - k
            else:
                accepted += j - k
                assert out.vel is not None and out.acc is not None  # given vel and acc, the guard returns both
                nonfinite += int((~np.isfinite(out.pos).all(1) | ~np.isfinite(out.vel).all(1)
                                  | ~np.isfinite(out.acc).all(1)).sum())
                outside += int((~((out.pos >= lo) & (out.pos <= hi)).all(1)).sum())
                last_t = float(t[j - 1])
            k = j
            continue
        try:  # a row the guard must refuse
            sp = guard.apply(t[k], pos[k], vel[k], acc[k])
        except SafetyRefusal:
            refused += 1
        except Exception:  # noqa: BLE001
            crashes += 1
        else:  # accepted after all (cannot happen for these rows): still counted honestly
            accepted += 1
            values = (sp.t, *sp.pos, *(sp.vel or ()), *(sp.acc or ()), sp.yaw)
            nonfinite += not all(math.isfinite(v) for v in values)
            last_t = float(t[k])
        k += 1
    s = guard.stats
    nonfinite += not math.isfinite(s.max_shift_m)
    return FuzzCounts(n, accepted, refused, nonfinite, crashes, outside)
