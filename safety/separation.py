"""Separation between the vehicles of one session: how close two paths come, and whether a setpoint may fly.

Pure functions over lab-frame positions (m, z up), for two uses:

- before anything flies (`hil check --session`, `hil fly --session`): every pair's paths (the placed
  references, or the positions an in-process simulation predicts) on one clock, t = 0 the common start
  tick; a path that ended holds its last point (its vehicle hovers there, then lands). ``first_breach``
  gives the earliest instant a pair comes closer than the minimum, ``closest`` the pair's least distance;
- in flight (`hil fly --session`): ``admits`` says whether a setpoint keeps the minimum from every other
  vehicle's latest position and latest setpoint; a vehicle whose next setpoint does not keeps its last
  safe one (``hil.fly.multi`` holds it and says so once per episode).

The distance is Euclidean in 3D between vehicle centres: ``min_m`` must cover both vehicles' radii
(a Crazyflie 2.x is 92 mm motor to motor) and their tracking error.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from safety.profile import Vec3

GRID_DT_S = 1.0 / 120.0  # s: the common clock pairs are compared on (4x the bundled trials' 30 fps)


@dataclass(frozen=True)
class Approach:
    """Where two vehicles' paths come closest (or first too close)."""

    a: str  # vehicle name
    b: str  # vehicle name
    t: float  # s from the common start
    distance_m: float  # m, centre to centre
    what: str  # "reference" | "predicted": which paths

    def refusal(self, min_m: float) -> str:
        """Return the one-line refusal of `hil check --session` for this approach."""
        return (f"vehicles {self.a} and {self.b}: {self.what} positions {self.distance_m:.3f} m apart at "
                f"t = {self.t:.2f} s, below [separation] min_m = {min_m:g} m")

    def as_dict(self) -> dict[str, object]:
        """Return the JSON form (session.json, `hil check --session --json`)."""
        return {"a": self.a, "b": self.b, "t": round(self.t, 3), "distance_m": round(self.distance_m, 4),
                "what": self.what}


def on_grid(t: np.ndarray, pos: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Return (M, 3): ``pos`` (N, 3) at times ``t`` (N,) s from its own first sample, sampled at ``grid`` (M,) s
    (linear between samples, the first point before, the last point held after)."""
    t = np.asarray(t, dtype=np.float64)
    t = t - t[0]
    pos = np.asarray(pos, dtype=np.float64)
    return np.stack([np.interp(grid, t, pos[:, i]) for i in range(3)], axis=1)


def _grid(paths: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    end = max(float(np.asarray(t)[-1] - np.asarray(t)[0]) for t, _ in paths)
    return np.arange(0.0, end + GRID_DT_S, GRID_DT_S)


def pair_distances(paths: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, dict[tuple[int, int],
                                                                                              np.ndarray]]:
    """Return (grid (M,) s, {(i, j): distance (M,) m}) for every pair i < j of ``paths`` [(t, pos)]."""
    grid = _grid(paths)
    sampled = [on_grid(t, p, grid) for t, p in paths]
    return grid, {(i, j): np.linalg.norm(sampled[i] - sampled[j], axis=1)
                  for i, j in itertools.combinations(range(len(paths)), 2)}


def closest(names: Sequence[str], paths: Sequence[tuple[np.ndarray, np.ndarray]], what: str) -> Approach | None:
    """Return the closest approach over every pair of ``paths`` (None with fewer than two)."""
    if len(paths) < 2:
        return None
    grid, dist = pair_distances(paths)
    best: Approach | None = None
    for (i, j), d in dist.items():
        k = int(np.argmin(d))
        if best is None or d[k] < best.distance_m:
            best = Approach(names[i], names[j], float(grid[k]), float(d[k]), what)
    return best


def first_breach(names: Sequence[str], paths: Sequence[tuple[np.ndarray, np.ndarray]], min_m: float,
                 what: str) -> Approach | None:
    """Return the earliest instant any pair of ``paths`` is closer than ``min_m`` (m), or None if none is."""
    if len(paths) < 2:
        return None
    grid, dist = pair_distances(paths)
    first: Approach | None = None
    for (i, j), d in dist.items():
        below = np.flatnonzero(d < min_m)
        if below.size and (first is None or grid[below[0]] < first.t):
            k = int(below[0])
            first = Approach(names[i], names[j], float(grid[k]), float(d[k]), what)
    return first


def nearest(point: Sequence[float], others: Iterable[Sequence[float] | None]) -> float:
    """Return the distance (m) from ``point`` to the nearest of ``others`` (None entries skipped; inf if none)."""
    best = math.inf
    for o in others:
        if o is not None:
            best = min(best, math.dist(point, o))
    return best


def admits(point: Sequence[float], others: Iterable[Sequence[float] | None], min_m: float) -> bool:
    """Return True when ``point`` is at least ``min_m`` (m) from every one of ``others`` (None: unknown)."""
    return nearest(point, others) >= min_m


def held_point(candidate: Vec3, last_safe: Vec3 | None, others: Sequence[Vec3 | None], min_m: float) -> Vec3 | None:
    """Return the point to fly instead of ``candidate``: None when it is admitted, else ``last_safe``
    (or ``candidate`` itself when nothing safe was flown yet: the pre-flight check refused such a start)."""
    if admits(candidate, others, min_m):
        return None
    return last_safe if last_safe is not None else candidate
