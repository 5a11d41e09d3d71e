"""Placement: a trajectory's path (x, z, or x, y, z in 3D) as a lab-frame path (x, y, z).

The trajectory's x becomes lab x, its z (up) lab z; a 3D trajectory's y
(lateral) becomes lab y, and a planar one's lab y stays at the origin's y
(the kick is a sagittal-plane motion). The first sample lands on
the profile's origin; the profile's scale multiplies every displacement from
the first sample, and therefore every velocity and acceleration too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from safety.profile import LabProfile
from trajectories.trajectory import Trajectory


class SmoothedLike(Protocol):
    """What `place_smoothed` reads: `trajectories.smoothing.Smoothed` has these fields."""

    # read-only (properties), so a frozen dataclass such as Smoothed is one
    @property
    def t(self) -> np.ndarray: ...  # (N,) s
    @property
    def x(self) -> np.ndarray: ...  # (N,) m
    @property
    def z(self) -> np.ndarray: ...  # (N,) m
    @property
    def vx(self) -> np.ndarray: ...  # (N,) m/s
    @property
    def vz(self) -> np.ndarray: ...  # (N,) m/s
    @property
    def ax(self) -> np.ndarray: ...  # (N,) m/s^2
    @property
    def az(self) -> np.ndarray: ...  # (N,) m/s^2
    @property
    def y(self) -> np.ndarray | None: ...  # (N,) m, lateral; None: planar
    @property
    def vy(self) -> np.ndarray | None: ...  # (N,) m/s
    @property
    def ay(self) -> np.ndarray | None: ...  # (N,) m/s^2


@dataclass(frozen=True, eq=False)
class PlacedPath:
    """A path in the lab frame (z up); read-only float64 arrays."""

    t: np.ndarray  # (N,) s, the trajectory's own times
    pos: np.ndarray  # (N, 3) m, lab frame
    vel: np.ndarray | None = None  # (N, 3) m/s, from a smoothed trajectory; None for a raw one
    acc: np.ndarray | None = None  # (N, 3) m/s^2, idem

    def __post_init__(self) -> None:
        for name in ("t", "pos", "vel", "acc"):
            arr = getattr(self, name)
            if arr is None:
                continue
            arr = np.array(arr, dtype=np.float64, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])


def _lab(profile: LabProfile, dx: np.ndarray, dz: np.ndarray, offset: bool,
         dy: np.ndarray | None = None) -> np.ndarray:
    """Return (N, 3): ``scale*(dx, dy, dz)`` (dy 0 when None), plus the origin when ``offset``."""
    s = profile.placement.scale
    out = np.zeros((dx.shape[0], 3))
    out[:, 0] = s * dx
    if dy is not None:
        out[:, 1] = s * dy
    out[:, 2] = s * dz
    if offset:
        out += np.asarray(profile.placement.origin, dtype=np.float64)
    return out


def place(traj: Trajectory, profile: LabProfile) -> PlacedPath:
    """Return the lab-frame path of ``traj``: ``origin + scale*(x - x0, y - y0, z - z0)`` (m; y - y0 = 0 if planar)."""
    x = np.asarray(traj.x, dtype=np.float64)
    z = np.asarray(traj.z, dtype=np.float64)
    y = None if traj.y is None else np.asarray(traj.y, dtype=np.float64)
    return PlacedPath(traj.t, _lab(profile, x - x[0], z - z[0], offset=True, dy=None if y is None else y - y[0]))


def place_smoothed(smoothed: SmoothedLike, profile: LabProfile) -> PlacedPath:
    """Return the lab-frame path of a smoothed trajectory, with velocity and acceleration.

    Positions are anchored on the smoothed path's own first sample, exactly
    as `place` anchors the raw one; velocities (m/s) and accelerations
    (m/s^2) are scaled, not offset.
    """
    x = np.asarray(smoothed.x, dtype=np.float64)
    z = np.asarray(smoothed.z, dtype=np.float64)
    y, vy, ay = (None if a is None else np.asarray(a, dtype=np.float64)
                 for a in (getattr(smoothed, "y", None), getattr(smoothed, "vy", None), getattr(smoothed, "ay", None)))
    return PlacedPath(
        smoothed.t,
        _lab(profile, x - x[0], z - z[0], offset=True, dy=None if y is None else y - y[0]),
        _lab(profile, np.asarray(smoothed.vx, dtype=np.float64), np.asarray(smoothed.vz, dtype=np.float64),
             offset=False, dy=vy),
        _lab(profile, np.asarray(smoothed.ax, dtype=np.float64), np.asarray(smoothed.az, dtype=np.float64),
             offset=False, dy=ay),
    )
