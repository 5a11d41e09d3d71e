"""The geofence: an axis-aligned box in the lab frame, with containment, clamping and margins.

Two boxes come from one lab profile: `inner` (the fence minus the margin),
where every setpoint must stay, and `outer` (the fence itself), which the
vehicle's measured position must never leave. The margin is the room the
vehicle's tracking error gets between the two.

The scalar methods use plain float math (they run once per setpoint at video
rate and in the runtime monitor); the ``*_path`` methods take (N, 3) arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from safety.profile import LabProfile, Vec3


@dataclass(frozen=True)
class Geofence:
    """An axis-aligned box ``lo <= p <= hi`` (m, lab frame, z up); faces count as inside."""

    lo: Vec3  # m, lower corner
    hi: Vec3  # m, upper corner

    @classmethod
    def inner(cls, profile: LabProfile) -> "Geofence":
        """Return the box setpoints must stay in: the profile's fence minus its margin."""
        return cls(profile.fence.inner_min, profile.fence.inner_max)

    @classmethod
    def outer(cls, profile: LabProfile) -> "Geofence":
        """Return the profile's fence itself (what the vehicle must never leave)."""
        return cls(profile.fence.min, profile.fence.max)

    def contains(self, p: Sequence[float]) -> bool:
        """Return True when the point ``p`` (m) is inside the box or on a face (False for NaN)."""
        lo, hi = self.lo, self.hi
        return lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and lo[2] <= p[2] <= hi[2]

    def clamp(self, p: Sequence[float]) -> Vec3:
        """Return the point of the box nearest to ``p`` (m): ``p`` itself when inside."""
        lo, hi = self.lo, self.hi
        return (
            min(max(p[0], lo[0]), hi[0]),
            min(max(p[1], lo[1]), hi[1]),
            min(max(p[2], lo[2]), hi[2]),
        )

    def distance_to_boundary(self, p: Sequence[float]) -> float:
        """Return the signed distance (m) from ``p`` to the box surface: > 0 inside, < 0 outside.

        Inside it is the distance to the nearest face; outside, minus the
        Euclidean distance to the box.
        """
        lo, hi = self.lo, self.hi
        inside = min(p[i] - lo[i] for i in range(3))
        inside = min(inside, min(hi[i] - p[i] for i in range(3)))
        if inside >= 0.0:
            return inside
        out = 0.0
        for i in range(3):
            d = max(lo[i] - p[i], 0.0, p[i] - hi[i])
            out += d * d
        return -math.sqrt(out)

    def contains_path(self, pos: np.ndarray) -> np.ndarray:
        """Return a (N,) bool array: which rows of ``pos`` (N, 3) are inside the box."""
        pos = np.asarray(pos, dtype=np.float64)
        return np.all((pos >= np.asarray(self.lo)) & (pos <= np.asarray(self.hi)), axis=1)

    def clamp_path(self, pos: np.ndarray) -> np.ndarray:
        """Return ``pos`` (N, 3) with every row clamped into the box."""
        return np.clip(np.asarray(pos, dtype=np.float64), np.asarray(self.lo), np.asarray(self.hi))

    def distance_path(self, pos: np.ndarray) -> np.ndarray:
        """Return the (N,) signed distances (m) of the rows of ``pos`` to the box surface (> 0 inside)."""
        pos = np.asarray(pos, dtype=np.float64)
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        inside = np.minimum((pos - lo).min(axis=1), (hi - pos).min(axis=1))
        excess = np.maximum(np.maximum(lo - pos, pos - hi), 0.0)
        return np.where(inside >= 0.0, inside, -np.sqrt((excess * excess).sum(axis=1)))
