"""A tracked image point as digitizing tools give it, and its conversion to a Trajectory.

Every importer reads its tool's layout into a :class:`PointTrack` (frame
numbers, image coordinates, a confidence per frame, where each frame came
from); :func:`to_trajectory` then does what is common to all of them:

- frames become time: ``t = (frame - first_frame) / fps``; frames missing from
  the file are treated as low-confidence frames;
- pixels become metres by ``m_per_px`` (``--m-per-px K``, or
  ``--calib-m M / --calib-px N`` from a known length in the image);
- image y points down, the trajectory's z points up: ``z = -(y - y0) * m_per_px``
  (unless the tool's coordinates already point up, as OSP Tracker's do);
- the path starts at (0, 0) at t = 0;
- a 3D track (mocap, triangulated DeepLabCut: ``w`` set) gives a 3D trajectory
  whose lateral y is ``(w - w0) * m_per_px``, gap-handled with u and v;
- low-confidence frames (confidence below ``min_confidence``, or missing) are
  either refused (``refuse``: the first one is named) or bridged (``bridge``):
  interior gaps up to ``MAX_BRIDGE_S`` are linearly interpolated, longer ones
  are refused, and leading/trailing low-confidence frames are trimmed (we
  never extrapolate a kick we did not see).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from trajectories.csvio import decode_text
from trajectories.errors import InputError
from trajectories.files import MAX_TRAJECTORY_BYTES, read_input_file
from trajectories.trajectory import Trajectory

MAX_BRIDGE_S = 0.5  # s: a gap longer than a whole kick stroke (0.2-0.6 s) is not invented
DEFAULT_MIN_CONFIDENCE = 0.6  # DeepLabCut's usual p-cutoff for plotting is 0.6
LOW_CONFIDENCE_POLICIES = ("bridge", "refuse")


@dataclass(frozen=True, eq=False)
class PointTrack:
    """One tracked point read from a tool's file, before calibration."""

    path: str  # the file or folder it came from
    tool: str  # "dlc", "kinovea", "tracker", "openpose", "pixels"
    point: str  # the point's name in that tool
    frame: np.ndarray  # (n,) int, strictly increasing frame numbers
    u: np.ndarray  # (n,) horizontal image coordinate (px, or the tool's unit); NaN = missing
    v: np.ndarray  # (n,) vertical image coordinate, down unless v_up; NaN = missing
    confidence: np.ndarray | None  # (n,) 0..1, or None when the tool has none
    where: Sequence[str]  # (n,) "file:line" or file name naming each frame's origin
    v_up: bool = False  # True when v already points up (OSP Tracker world coordinates)
    unit: str = "px"  # what one u/v unit is, for messages and metadata
    w: np.ndarray | None = None  # (n,) lateral coordinate of a 3D track (the unit of u), NaN = missing; None: planar


def choose_point(names: Sequence[str], point: str | None, path: str) -> str:
    """Return the point to import: ``point`` if given, else the only one, else the one named like "ankle"."""
    unique = list(dict.fromkeys(names))
    if not unique:
        raise InputError(f"{path}: no tracked points found")
    if point is not None:
        if point in unique:
            return point
        raise InputError(f"{path}: --point {point!r} not found (points: {', '.join(unique)})")
    if len(unique) == 1:
        return unique[0]
    ankles = [n for n in unique if "ankle" in n.lower()]
    if len(ankles) == 1:
        return ankles[0]
    if ankles:
        raise InputError(f"{path}: several ankle points, choose one with --point: {', '.join(ankles)}")
    raise InputError(f"{path}: several points and none named like 'ankle', choose one with --point: "
                     f"{', '.join(unique)}")


def parse_axes_any(text: str) -> list[tuple[int, float]]:
    """Return the (file axis, sign) pairs of ``--axes``: two (``x,z``: horizontal, up) or three (``x,y,z``:
    horizontal, lateral, up, a 3D import), each axis of the file at most once."""
    parts = [p.strip().lower() for p in text.split(",")]
    got = []
    for p in parts:
        m = re.fullmatch(r"([+-]?)([xyz])", p)
        if m is None:
            break
        got.append(("xyz".index(m.group(2)), -1.0 if m.group(1) == "-" else 1.0))
    if len(parts) not in (2, 3) or len(got) != len(parts) or len({a for a, _ in got}) != len(got):
        raise InputError(f"--axes {text!r}: two different lab axes of the file, horizontal then up "
                         f"(x,z; -y,z; x,y for a y-up system), or all three for a 3D trajectory: horizontal, "
                         f"lateral, up (x,y,z; x,-z,y for a y-up system)")
    return got


def parse_axes(text: str) -> tuple[tuple[int, float], tuple[int, float], int]:
    """Return ((horizontal axis, sign), (up axis, sign), the axis left out) of ``--axes`` like ``x,z`` or ``-y,z``."""
    got = parse_axes_any(text)
    if len(got) != 2:
        raise InputError(f"--axes {text!r}: two different lab axes of the file, horizontal then up "
                         f"(x,z; -y,z; x,y for a y-up system)")
    off = ({0, 1, 2} - {got[0][0], got[1][0]}).pop()
    return got[0], got[1], off


def resolve_scale(m_per_px: float | None, calib_px: float | None, calib_m: float | None) -> float:
    """Return metres per pixel from ``--m-per-px K`` or ``--calib-px N --calib-m M`` (exactly one way)."""
    if m_per_px is not None and (calib_px is not None or calib_m is not None):
        raise InputError("--m-per-px: give either --m-per-px or --calib-px with --calib-m, not both")
    if m_per_px is not None:
        if not (math.isfinite(m_per_px) and m_per_px > 0):
            raise InputError(f"--m-per-px: must be a positive number, got {m_per_px}")
        return float(m_per_px)
    if calib_px is None and calib_m is None:
        raise InputError("--m-per-px: a scale is required: --m-per-px K or --calib-px N --calib-m M")
    if calib_px is None or calib_m is None:
        missing = "--calib-m" if calib_m is None else "--calib-px"
        raise InputError(f"{missing}: --calib-px and --calib-m go together (a known length: N pixels are M metres)")
    for name, val in (("--calib-px", calib_px), ("--calib-m", calib_m)):
        if not (math.isfinite(val) and val > 0):
            raise InputError(f"{name}: must be a positive number, got {val}")
    return float(calib_m) / float(calib_px)


def _runs(bad: np.ndarray) -> list[tuple[int, int]]:
    """Return [start, stop) index runs where ``bad`` is True."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def to_trajectory(
    track: PointTrack,
    fps: float,
    m_per_px: float,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    low_confidence: str = "bridge",
    traj_id: str | None = None,
) -> Trajectory:
    """Return the calibrated, z-up, gap-handled Trajectory of ``track`` (see the module docstring)."""
    frame = _checked_frames(track, fps, min_confidence, low_confidence)
    path = track.path
    n = int(frame[-1] - frame[0]) + 1
    idx = frame - frame[0]
    u = np.full(n, np.nan)
    v = np.full(n, np.nan)
    conf = np.zeros(n)
    present = np.zeros(n, dtype=bool)
    where = [""] * n
    u[idx], v[idx], present[idx] = track.u, track.v, True
    lat = None
    if track.w is not None:
        lat = np.full(n, np.nan)
        lat[idx] = track.w
    conf[idx] = 1.0 if track.confidence is None else track.confidence
    for k, w in zip(idx.tolist(), track.where, strict=True):
        where[k] = w
    seen = np.isfinite(u) & np.isfinite(v) & (np.isfinite(lat) if lat is not None else True)
    bad = ~present | ~seen | (conf < min_confidence)

    def describe(k: int) -> str:
        f = int(frame[0]) + k
        if not present[k]:
            return f"{path}: frame {f}: missing"
        if not seen[k]:
            return f"{where[k]}: frame {f}: point {track.point!r} has no position"
        return (f"{where[k]}: frame {f}: point {track.point!r} confidence {conf[k]:.3f} "
                f"< --min-confidence {min_confidence:g}")

    if low_confidence == "refuse" and bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise InputError(f"{describe(k)} (--low-confidence refuse; {int(bad.sum())} such frames)")

    good = np.flatnonzero(~bad)
    if good.size < 2:
        raise InputError(f"{path}: point {track.point!r}: fewer than 2 frames with confidence >= {min_confidence:g}")
    lo, hi = int(good[0]), int(good[-1]) + 1  # trim low-confidence frames at the ends
    trimmed = lo + (n - hi)
    max_gap = int(math.floor(MAX_BRIDGE_S * fps + 1e-9))
    bridged = 0
    for a, b in _runs(bad[lo:hi]):
        a, b = a + lo, b + lo
        if b - a > max_gap:
            raise InputError(
                f"{describe(a)}: a gap of {b - a} frames ({(b - a) / fps:.2f} s) up to frame {int(frame[0]) + b - 1}"
                f" is longer than {MAX_BRIDGE_S} s; not bridged (fix the tracking or cut the clip)"
            )
        bridged += b - a
    ks = np.arange(lo, hi)
    u = np.interp(ks, good, u[good])
    v = np.interp(ks, good, v[good])
    sign = 1.0 if track.v_up else -1.0  # image y down -> z up
    x = (u - u[0]) * m_per_px
    z = sign * (v - v[0]) * m_per_px + 0.0  # + 0.0: no negative zeros
    y = None
    if lat is not None:
        lat = np.interp(ks, good, lat[good])
        y = (lat - lat[0]) * m_per_px + 0.0
    t = (ks - lo) / float(fps)
    meta = _metadata(track, int(frame[0]) + lo, bridged, trimmed, m_per_px, min_confidence, low_confidence)
    return Trajectory(t=t, x=x, z=z, fps=float(fps), id=traj_id or _stem(path), source=track.tool, metadata=meta,
                      y=y)


def _checked_frames(track: PointTrack, fps: float, min_confidence: float, low_confidence: str) -> np.ndarray:
    """Return the track's frame numbers; InputError naming the option or the line for anything unusable."""
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps: must be a positive number, got {fps}")
    if not (0.0 <= min_confidence <= 1.0):
        raise InputError(f"--min-confidence: must be within 0..1, got {min_confidence}")
    if low_confidence not in LOW_CONFIDENCE_POLICIES:
        raise InputError(f"--low-confidence: must be bridge or refuse, got {low_confidence!r}")
    frame = np.asarray(track.frame, dtype=np.int64)
    if frame.size == 0:
        raise InputError(f"{track.path}: no frames")
    if np.any(np.diff(frame) <= 0):
        k = int(np.flatnonzero(np.diff(frame) <= 0)[0]) + 1
        raise InputError(f"{track.where[k]}: frame {frame[k]} does not follow frame {frame[k - 1]}; frames must "
                         "increase")
    return frame


def _metadata(track: PointTrack, first_frame: int, bridged: int, trimmed: int, m_per_px: float,
              min_confidence: float, low_confidence: str) -> dict[str, str]:
    """Return the trajectory file's metadata of an imported track."""
    meta = {
        "format": track.tool,
        "source_file": track.path,
        "point": track.point,
        "first_frame": str(first_frame),
        "bridged_frames": str(bridged),
        "trimmed_frames": str(trimmed),
        "min_confidence": f"{min_confidence:g}",
        "low_confidence": low_confidence,
    }
    if track.unit == "px":
        meta["m_per_px"] = f"{m_per_px:.9g}"  # the pixel quantum: smoothing sizes its noise from it
    else:
        meta["unit"] = track.unit
        meta["m_per_unit"] = f"{m_per_px:.9g}"
    return meta


def _stem(path: str) -> str:
    p = Path(path)
    return p.stem if p.suffix else p.name


def read_text(path: str, what: str) -> str:
    """Return the UTF-8 text of the file at ``path`` (InputError for missing, binary or unreadable files)."""
    data = read_input_file(path, what, MAX_TRAJECTORY_BYTES)
    if not data.strip():
        raise InputError(f"{path}:1: empty file")
    return decode_text(data, path, what)


def parse_float(cell: str, where: str, field: str, decimal_comma: bool = False) -> float:
    """Return ``cell`` as a float (empty or 'nan' -> NaN: a missing point), else InputError naming it."""
    text = cell.strip().strip('"').strip()
    if text == "" or text.lower() == "nan":
        return float("nan")
    if decimal_comma:
        text = text.replace(",", ".")
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: {field}: {cell.strip()[:40]!r} is not a number") from None
    if math.isinf(value):
        raise InputError(f"{where}: {field}: non-finite value {cell.strip()!r}")
    return value
