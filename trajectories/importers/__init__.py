"""Importers for how labs digitize video (DeepLabCut, Kinovea, OSP Tracker, OpenPose, pixel CSV) and record mocap (C3D).

:func:`import_file` reads ``src`` in format ``fmt`` into a
:class:`~trajectories.importers.track.PointTrack` (one module per tool) and
converts it to a calibrated, z-up :class:`~trajectories.Trajectory`
(:func:`~trajectories.importers.track.to_trajectory`: frames -> seconds,
pixels -> metres, image y down -> z up, low-confidence frames bridged or
refused).
"""

from __future__ import annotations

import math
from dataclasses import replace

from trajectories.errors import InputError
from trajectories.importers import c3d, dlc, kinovea, openpose, pixels, tracker
from trajectories.importers.track import (
    DEFAULT_MIN_CONFIDENCE,
    LOW_CONFIDENCE_POLICIES,
    MAX_BRIDGE_S,
    resolve_scale,
    to_trajectory,
)
from trajectories.trajectory import Trajectory

FORMATS = {
    "dlc": "DeepLabCut CSV (scorer/bodyparts/coords header rows; 2D, or 3D triangulated x,y,z)",
    "kinovea": "Kinovea CSV trajectory export",
    "tracker": "OSP Tracker data export (t, x, y columns)",
    "openpose": "OpenPose folder of per-frame *_keypoints.json (BODY_25)",
    "pixels": "CSV with frame,x,y in image pixels",
    "c3d": "C3D motion capture (Vicon, OptiTrack, Qualisys): one labelled marker, two lab axes",
}
METRIC_FORMATS = ("c3d",)  # formats in lab units with their own frame rate: no --fps, no pixel scale

__all__ = ["FORMATS", "import_file", "MAX_BRIDGE_S", "DEFAULT_MIN_CONFIDENCE", "LOW_CONFIDENCE_POLICIES"]


def import_file(
    src: str,
    fmt: str,
    point: str | None = None,
    fps: float | None = 30.0,
    m_per_px: float | None = None,
    calib_px: float | None = None,
    calib_m: float | None = None,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    low_confidence: str = "bridge",
    leg: str | None = None,
    axes: str | None = None,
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
    if fmt in METRIC_FORMATS:
        return _import_metric(str(src), fmt, point, fps, m_per_px, calib_px, calib_m, min_confidence,
                              low_confidence, leg, axes)
    if leg is not None:
        raise InputError(f"--leg: only with --format {', '.join(METRIC_FORMATS)} (pick a video tool's point with "
                         f"--point)")
    if axes is not None and fmt != "dlc":
        raise InputError(f"--axes: only with --format c3d or a DeepLabCut 3D file (a {fmt} file has one image plane)")
    if fps is None:
        raise InputError(f"--fps: required with --format {fmt} (the video's frame rate)")
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps: must be a positive number, got {fps}")
    scale = resolve_scale(m_per_px, calib_px, calib_m)
    src = str(src)
    meta: dict[str, str] = {}
    if fmt == "tracker":  # Tracker's t column must be checked against the frame rate
        track = tracker.read(src, point, float(fps))
    elif fmt == "dlc":
        track, meta = dlc.read(src, point, axes)
        if "off_plane_range_units" in meta:
            meta["off_plane_range_m"] = f"{float(meta.pop('off_plane_range_units')) * scale:.4f}"
    else:
        track = {"kinovea": kinovea, "openpose": openpose, "pixels": pixels}[fmt].read(src, point)
    traj = to_trajectory(track, fps=float(fps), m_per_px=scale, min_confidence=min_confidence,
                         low_confidence=low_confidence)
    return replace(traj, metadata={**traj.metadata, **meta}) if meta else traj


def _import_metric(src: str, fmt: str, point: str | None, fps: float | None, m_per_px: float | None,
                   calib_px: float | None, calib_m: float | None, min_confidence: float, low_confidence: str,
                   leg: str | None, axes: str | None) -> Trajectory:
    """Import a file in lab units with its own frame rate (C3D): no pixel scale, --fps only to check it."""
    for option, given in (("--m-per-px", m_per_px), ("--calib-px", calib_px), ("--calib-m", calib_m)):
        if given is not None:
            raise InputError(f"{option}: not with --format {fmt} (the file's POINT:UNITS give metres)")
    track, rate, meta = c3d.read(src, point, leg, axes or "x,z")
    if fps is not None and not math.isclose(fps, rate, rel_tol=1e-6):
        raise InputError(f"--fps {fps:g}: {src} was recorded at {rate:g} Hz (POINT:RATE); leave --fps out")
    traj = to_trajectory(track, fps=rate, m_per_px=1.0, min_confidence=min_confidence, low_confidence=low_confidence)
    return replace(traj, metadata={**traj.metadata, **meta})
