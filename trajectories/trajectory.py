"""The trajectory type every part of kickflight consumes."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectory:
    """An ankle path, sampled at video rate: planar (x, z) or, with ``y``, in 3D (x, y, z).

    Arrays are read-only float64 of equal length n >= 2. ``y`` is None for a
    planar (sagittal-plane) trajectory, which CSV v1 stores and placement keeps
    at the origin's lab y; a 3D one (CSV v2) has its lateral y placed like x and z.
    """

    t: np.ndarray  # (n,) s, strictly increasing, t[0] usually 0
    x: np.ndarray  # (n,) m, horizontal in the image plane
    z: np.ndarray  # (n,) m, vertical in the image plane, up
    fps: float  # frames per second of the source video
    id: str  # trial id ("S2-T4") or file stem
    source: str  # "synthetic", "dlc", "kinovea", ... or a free text
    metadata: Mapping[str, str] = field(default_factory=dict)  # other header keys, kept verbatim
    y: np.ndarray | None = None  # (n,) m, lateral (left of x, z up); None: planar


    def __post_init__(self) -> None:
        for name in ("t", "x", "z", "y"):
            if getattr(self, name) is None:
                continue
            arr = np.array(getattr(self, name), dtype=np.float64, copy=True)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        if not (self.t.shape == self.x.shape == self.z.shape) or self.t.ndim != 1:
            raise ValueError("t, x, z must be 1-D arrays of equal length")
        if self.y is not None and self.y.shape != self.t.shape:
            raise ValueError("y must be a 1-D array as long as t")

    @property
    def is_3d(self) -> bool:
        """True when the trajectory has a lateral y column (CSV v2)."""
        return self.y is not None

    @property
    def lateral(self) -> np.ndarray:
        """Return y (m), or zeros for a planar trajectory."""
        return self.y if self.y is not None else np.zeros_like(self.t)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1] - self.t[0])
