"""Guard fuzzing at scale: setpoints generated, refused, non-finite outputs, crashes.

`python -m bench fuzz [--n N]` (default 10^6 setpoints) offers the guard the same adversarial
streams as tests/test_safety_fuzz.py (NaN, inf, subnormal, huge values, subnormal/zero/
negative/huge time steps) over a grid of mixtures, scales and the default plus a wide profile.
Zero non-finite outputs, zero crashes and zero positions outside the fence are the targets.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from safety.fuzz import FuzzCounts, run, stream
from safety.profile import DEFAULT_PROFILE, profile_from_mapping

PER_STREAM = 20_000


def main(argv: list[str]) -> None:
    """Print the fuzz figures; ``--n N`` sets the number of setpoints."""
    n = 1_000_000
    for a in argv:
        if a.startswith("--n="):
            n = int(float(a[4:]))
    wide = profile_from_mapping({
        "placement": {"origin": [0.0, 0.0, 500.0], "scale": 100.0},
        "fence": {"min": [-1000.0, -1000.0, 0.0], "max": [1000.0, 1000.0, 1000.0], "margin": 10.0},
        "limits": {"max_speed": 50.0, "max_accel": 200.0},
    }, source="wide")
    grid = itertools.cycle(itertools.product(
        (DEFAULT_PROFILE, wide), (1e-3, 0.01, 0.1), (0.0, 0.01, 0.5), (0.5, 1e3, 1e154, 1e300)))
    rng = np.random.default_rng(14)
    total = FuzzCounts(0, 0, 0, 0, 0, 0)
    start = time.perf_counter()
    while total.setpoints < n:
        profile, p_special, p_dt, scale = next(grid)
        total = total + run(profile, *stream(rng, PER_STREAM, p_special, p_dt, scale))
    took = time.perf_counter() - start
    print(f"{'setpoints generated':<28}{total.setpoints:>12,}")
    print(f"{'accepted (guarded)':<28}{total.accepted:>12,}")
    print(f"{'refused (SafetyRefusal)':<28}{total.refused:>12,}")
    print(f"{'non-finite outputs':<28}{total.nonfinite_outputs:>12,}   target 0")
    print(f"{'crashes':<28}{total.crashes:>12,}   target 0")
    print(f"{'outside fence-minus-margin':<28}{total.outside_fence:>12,}   target 0")
    print(f"{'time':<28}{took:>11.1f} s  ({1e6 * took / total.setpoints:.1f} us per setpoint)")
