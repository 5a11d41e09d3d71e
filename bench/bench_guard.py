"""Safety guard: `apply_path` speed against per-row `apply`, and how far shaping moves the bundled trials.

The second table is where ``safety.guard.CATCHUP_TAU_S`` comes from: the
largest setpoint shift (mm) the guard makes per bundled trial under the
default profile, for several catch-up time constants (0 = time-optimal
chase at the braking limit), with the chosen one marked; and, for a 0.3 m
step, the overshoot and the time until the guard is exactly on it again.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

import safety.guard as guard_mod
from safety.guard import Guard
from safety.placement import place
from safety.profile import DEFAULT_PROFILE
from trajectories import load_trajectory
from trajectories.dataset import bundled_ids

TAUS = (0.0, 0.1, 0.3, 0.5)  # s


def _timed(fn, repeat: int = 5) -> float:
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - start)
    return statistics.median(runs)


def main(argv: list[str]) -> None:
    """Print the timing table and the shaping table."""
    n = 5000
    t = np.arange(n) / 30.0
    rng = np.random.default_rng(0)
    smooth = np.c_[0.05 * np.sin(3 * t), np.zeros(n), 1.0 + 0.05 * np.cos(5 * t)] + rng.normal(0, 0.001, (n, 3))
    wild = rng.uniform(-2.0, 2.0, (n, 3))
    print(f"{'path (5000 setpoints)':<28}{'apply_path ms':>14}{'per-row apply ms':>18}{'ratio':>8}")
    for name, pos in (("infant-like, 1 mm noise", smooth), ("random jumps in and out", wild)):
        # pos bound per iteration: each closure is timed within its own iteration (B023)
        path_s = _timed(lambda pos=pos: Guard(DEFAULT_PROFILE).apply_path(t, pos, pos, pos))

        def per_row(pos: np.ndarray = pos) -> None:
            g = Guard(DEFAULT_PROFILE)
            for k in range(n):
                g.apply(t[k], pos[k], pos[k], pos[k])

        row_s = _timed(per_row, repeat=3)
        print(f"{name:<28}{path_s * 1e3:>14.1f}{row_s * 1e3:>18.1f}{row_s / path_s:>7.1f}x")

    print()
    chosen = guard_mod.CATCHUP_TAU_S
    header = "".join(f"{f'tau {v:g} s' + (' *' if v == chosen else ''):>12}" for v in TAUS)
    print(f"{'max shift (mm), default profile':<32}{header}")
    cases = [(trial, place(load_trajectory(trial), DEFAULT_PROFILE)) for trial in bundled_ids()]
    ts = np.arange(300) / 30.0
    sine = np.c_[np.zeros(300), np.zeros(300), 1.0 + 0.05 * np.sin(2 * np.pi * 3.0 * ts)]
    step = np.c_[np.zeros(300), np.zeros(300), 1.0 + 0.3 * (ts >= 1.0)]

    def settle(out) -> float:
        on = np.flatnonzero((out.pos[:, 2] == step[:, 2]) & (ts >= 1.0))
        return float(ts[on[0]] - 1.0) if on.size else float("nan")

    try:
        for name, placed in cases:
            cells = []
            for tau in TAUS:
                guard_mod.CATCHUP_TAU_S = tau
                out = Guard(DEFAULT_PROFILE).apply_path(placed.t, placed.pos)
                cells.append(float(np.linalg.norm(out.pos - placed.pos, axis=1).max()) * 1e3)
            print(f"{name:<32}" + "".join(f"{c:>12.1f}" for c in cells))
        for name, pos, metric in (
            ("sine 3 Hz 5 cm (17.8 m/s^2)", sine, lambda out: np.abs(out.pos - sine).max() * 1e3),
            ("step 0.3 m: overshoot (mm)", step, lambda out: (out.pos[:, 2].max() - 1.3) * 1e3),
            ("step 0.3 m: settled after (s)", step, settle),
        ):
            cells = []
            for tau in TAUS:
                guard_mod.CATCHUP_TAU_S = tau
                cells.append(float(metric(Guard(DEFAULT_PROFILE).apply_path(ts, pos))))
            print(f"{name:<32}" + "".join(f"{c:>12.2f}" for c in cells))
    finally:
        guard_mod.CATCHUP_TAU_S = chosen
    print("(* = safety.guard.CATCHUP_TAU_S; hil check refuses a trial above limits.max_deviation = 20 mm)")
