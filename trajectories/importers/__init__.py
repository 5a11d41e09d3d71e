"""Importers for how labs digitize video: DeepLabCut, Kinovea, OSP Tracker, OpenPose, plain pixel CSV.

:func:`import_file` reads ``src`` in format ``fmt`` into a
:class:`~trajectories.importers.track.PointTrack` (one module per tool) and
converts it to a calibrated, z-up :class:`~trajectories.Trajectory`
(:func:`~trajectories.importers.track.to_trajectory`: frames -> seconds,
pixels -> metres, image y down -> z up, low-confidence frames bridged or
refused).
"""

from __future__ import annotations

import math

from trajectories.errors import InputError
from trajectories.importers import dlc, kinovea, openpose, pixels, tracker
from trajectories.importers.track import (
    DEFAULT_MIN_CONFIDENCE,
    LOW_CONFIDENCE_POLICIES,
    MAX_BRIDGE_S,
    resolve_scale,
    to_trajectory,
)
from trajectories.trajectory import Trajectory

FORMATS = {
    "dlc": "DeepLabCut CSV (scorer/bodyparts/coords header rows)",
    "kinovea": "Kinovea CSV trajectory export",
    "tracker": "OSP Tracker data export (t, x, y columns)",
    "openpose": "OpenPose folder of per-frame *_keypoints.json (BODY_25)",
    "pixels": "CSV with frame,x,y in image pixels",
}

__all__ = ["FORMATS", "import_file", "MAX_BRIDGE_S", "DEFAULT_MIN_CONFIDENCE", "LOW_CONFIDENCE_POLICIES"]


def import_file(
    src: str,
    fmt: str,
    point: str | None = None,
    fps: float = 30.0,
    m_per_px: float | None = None,
    calib_px: float | None = None,
    calib_m: float | None = None,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    low_confidence: str = "bridge",
) -> Trajectory:
    """Return the trajectory of one tracked point in ``src`` (format ``fmt``), in seconds and metres, z up.

    Raises
    ------
    InputError
        Unknown format, bad scale/fps/confidence options, or a malformed file
        (the message names the file and line or field).
    """
    if fmt not in FORMATS:
        raise InputError(f"--format: {fmt!r} is not one of {', '.join(FORMATS)}")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps: must be a positive number, got {fps}")
    scale = resolve_scale(m_per_px, calib_px, calib_m)
    src = str(src)
    if fmt == "tracker":  # Tracker's t column must be checked against the frame rate
        track = tracker.read(src, point, float(fps))
    else:
        track = {"dlc": dlc, "kinovea": kinovea, "openpose": openpose, "pixels": pixels}[fmt].read(src, point)
    return to_trajectory(track, fps=float(fps), m_per_px=scale, min_confidence=min_confidence,
                         low_confidence=low_confidence)
