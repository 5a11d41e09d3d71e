"""Hostile-input fuzzing at scale: guard setpoints, and CORRECTION.csv / GAINS.toml files.

`python -m bench fuzz [--n=N] [--files=F] [--seconds=S] [--fly-every=K]`

Setpoints (default 10^6): the guard gets the same adversarial streams as
tests/test_safety_fuzz.py (NaN, inf, subnormal, huge values, subnormal/zero/negative/huge time
steps) over a grid of mixtures, scales and the default plus a wide profile. Zero non-finite
outputs, zero crashes and zero positions outside the fence are the targets.

Files (default 10^5, or as many as fit in S seconds, default 300): each a valid CORRECTION.csv
(S2-T4, pid) or GAINS.toml with 1-3 hostile mutations (values such as 1e308, 1e400, NaN, a
400-digit integer, band and bound edges; broken headers, columns, rows, time grids; truncation,
NUL and invalid UTF-8 bytes, CRLF, a BOM, 100,000-character lines, TOML nested 10,000 deep),
written to disk and read as every command reads it (`hil.inputs`), then as `simulate` takes it:
a correction through `hil.replay.plan.fence_problem` and the guard, and every K-th accepted file
(default 10) flown in-process (`hil.batch.simulate.simulate_plan`) with the fence watched. An
outcome is accepted, refused (a KickflightError: exit 2 or 3) or an internal error (anything else).
Zero internal errors, zero guarded setpoints outside the fence and zero flights leaving it.
"""

from __future__ import annotations

import itertools
import time

import numpy as np

from bench import target
from bench.input_fuzz import FileCounts, fuzz_files
from safety.fuzz import FuzzCounts, run, stream
from safety.profile import DEFAULT_PROFILE, profile_from_mapping

PER_STREAM = 20_000


def _flag(argv: list[str], name: str, default: float) -> float:
    for a in argv:
        if a.startswith(f"--{name}="):
            return float(a.split("=", 1)[1])
    return default


def main(argv: list[str]) -> None:
    """Print the fuzz figures: guard setpoints, then input files."""
    fuzz_setpoints(int(_flag(argv, "n", 1_000_000)))
    wanted = int(_flag(argv, "files", 100_000))
    counts = fuzz_files(wanted, _flag(argv, "seconds", 300.0), int(_flag(argv, "fly-every", 10)))
    print_files(counts, wanted)


def print_files(c: FileCounts, wanted: int) -> None:
    """Print the input-file fuzz figures and record their targets (``wanted``: the files asked for)."""
    print(f"\n{'files generated':<34}{c.files:>10,}   ({c.corrections:,} CORRECTION.csv, {c.gains:,} GAINS.toml)")
    print(f"{'accepted':<34}{c.accepted:>10,}")
    print(f"{'refused (exit 2 or 3, one line)':<34}{c.refused:>10,}")
    first = f"  first: {c.first_internal}" if c.internal else ""
    print(f"{'internal errors':<34}{c.internal:>10,}   target 0{first}")
    print(f"{'guarded setpoints outside fence':<34}{c.guarded_outside:>10,}   target 0 (over {c.guarded:,} plans)")
    print(f"{'flights outside the fence':<34}{c.flights_outside:>10,}   target 0 (over {c.flights:,} flown in-process)")
    print(f"{'time':<34}{c.seconds:>9.1f} s  ({1e3 * c.seconds / max(c.files, 1):.2f} ms per file)")
    # a run cut short by --seconds has not fuzzed what was asked: --check says so instead of passing on fewer
    target("input-file fuzz: files generated", c.files, wanted, higher_is_better=True)
    target("input-file fuzz: internal errors", c.internal, 0, higher_is_better=False)
    target("input-file fuzz: guarded setpoints outside the fence", c.guarded_outside, 0, higher_is_better=False)
    target("input-file fuzz: flights outside the fence", c.flights_outside, 0, higher_is_better=False)


def fuzz_setpoints(n: int) -> None:
    """Print the guard fuzz figures over ``n`` generated setpoints (``--n=0``: none, files only)."""
    if n <= 0:
        return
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
