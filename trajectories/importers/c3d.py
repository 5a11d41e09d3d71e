"""C3D motion-capture files (Vicon, OptiTrack/Motive, Qualisys, Motion Analysis), read with ezc3d.

A C3D file holds labelled 3D marker positions in the lab (``POINT:LABELS``,
``POINT:UNITS``, ``POINT:RATE``), frames of them, and a residual per marker
and frame (negative: the marker was not seen; ezc3d gives NaN there). A
trajectory today is the ankle in its plane of motion, so the import takes one
marker (``--point LABEL``, or ``--leg left|right`` by the usual ankle labels:
Plug-in Gait's LANK/RANK, L_Ankle, RightAnkle ...) and two lab axes of the
file (``--axes x,z``: horizontal, then up; a sign flips one, ``-y,z``;
OptiTrack's y-up exports take ``x,y``). What the marker does off that plane
(the third axis) is measured and kept in the metadata, so a lab sees how much
of the kick a sagittal replay leaves out. ``--axes x,y,z`` (three axes of the
file: horizontal, lateral, up; ``x,-z,y`` for a y-up export) imports the
marker in 3D: a CSV v2 trajectory whose y is the lateral axis. The default
stays the planar ``x,z``.

The frame rate is the file's; units are converted to metres (mm, cm, m). Not
seen frames are low-confidence frames (bridged or refused as for every
importer, ``trajectories.importers.track.to_trajectory``).
"""

from __future__ import annotations

import math
import re
from typing import Any, Sequence

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, choose_point, parse_axes_any

UNIT_M = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}  # POINT:UNITS -> metres
DEFAULT_UNITS = "mm"  # C3D's convention (and every mocap vendor's) when POINT:UNITS is absent
LEGS = ("left", "right")


def read(path: str, point: str | None, leg: str | None, axes: str) -> tuple[PointTrack, float, dict[str, str]]:
    """Return (the marker's track in metres, the file's frame rate, metadata) of a C3D file."""
    picked = parse_axes_any(axes)
    c = _open(path)
    params = c["parameters"]
    labels = [str(s).strip() for s in _value(params, "POINT", "LABELS") or []]
    rate = _value(params, "POINT", "RATE")
    fps = float(rate[0]) if rate is not None and len(rate) else math.nan
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"{path}: POINT:RATE {fps:g} is not a frame rate")
    units = "".join(str(u) for u in (_value(params, "POINT", "UNITS") or [])).strip().lower() or DEFAULT_UNITS
    if units not in UNIT_M:
        raise InputError(f"{path}: POINT:UNITS {units!r}: not one of {', '.join(UNIT_M)}")
    name = pick_marker(labels, point, leg, path)
    k = labels.index(name)
    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # (4, markers, frames): x, y, z, 1; NaN: not seen
    if pts.ndim != 3 or pts.shape[1] <= k or pts.shape[2] < 2:
        raise InputError(f"{path}: marker {name!r}: fewer than 2 frames of points")
    scale = UNIT_M[units]
    first = int(c["header"]["points"]["first_frame"]) + 1  # C3D numbers frames from 1
    n = pts.shape[2]
    frame = np.arange(first, first + n, dtype=np.int64)
    xyz = pts[:3, k, :] * scale
    meta = {"c3d_axes": axes, "c3d_units": units, "c3d_rate_hz": f"{fps:g}"}
    h, v = picked[0], picked[-1]
    u, vv = h[1] * xyz[h[0]], v[1] * xyz[v[0]]
    w = picked[1][1] * xyz[picked[1][0]] if len(picked) == 3 else None  # 3D: the lateral axis
    seen = np.isfinite(u) & np.isfinite(vv) & (np.isfinite(w) if w is not None else True)
    if w is None:
        off = ({0, 1, 2} - {h[0], v[0]}).pop()
        out_of_plane = xyz[off][seen]
        if out_of_plane.size:
            meta["off_plane_axis"] = "xyz"[off]
            meta["off_plane_range_m"] = f"{float(np.ptp(out_of_plane)):.4f}"
    track = PointTrack(path=path, tool="c3d", point=name, frame=frame, u=u, v=vv, confidence=seen.astype(float),
                       where=[f"{path}: frame {f}" for f in frame.tolist()], v_up=True, unit="m", w=w)
    return track, fps, meta


def pick_marker(labels: Sequence[str], point: str | None, leg: str | None, path: str) -> str:
    """Return the marker to import: ``point`` by label, else the ankle of ``leg``, else choose_point's rule."""
    if point is not None and leg is not None:
        raise InputError("--leg: give --point LABEL or --leg left|right, not both")
    if leg is None:
        return choose_point(labels, point, path)
    if leg not in LEGS:
        raise InputError(f"--leg {leg!r}: must be left or right")
    side = leg[0]
    ankles = [s for s in labels if _is_ankle(s) and _side(s) == side]
    if len(ankles) == 1:
        return ankles[0]
    found = ", ".join(ankles) if ankles else "none"
    raise InputError(f"{path}: --leg {leg}: {len(ankles)} {leg} ankle markers ({found}); choose one with --point "
                     f"(markers: {', '.join(labels)})")


def _is_ankle(label: str) -> bool:
    s = label.lower().split(":")[-1]  # Vicon prefixes the subject: "Infant1:LANK"
    return "ankle" in s or s.endswith("ank")


def _side(label: str) -> str | None:
    s = label.lower().split(":")[-1]
    for word, side in (("left", "l"), ("right", "r")):
        if word in s:
            return side
    if re.match(r"[lr](_|\b|[a-z])", s):
        return s[0]
    if re.search(r"_[lr]$", s):
        return s[-1]
    return None


def _open(path: str) -> Any:
    import ezc3d  # lazy: a compiled reader (~50 ms to import), only for --format c3d

    try:
        with open(path, "rb") as fh:
            magic = fh.read(2)
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(magic) < 2 or magic[1] != 0x50:  # C3D: byte 2 of the header is 0x50 (80)
        raise InputError(f"{path}: not a C3D file (its header's second byte is not 0x50)")
    try:
        return ezc3d.c3d(path)
    except (RuntimeError, ValueError, IndexError, OSError) as exc:
        raise InputError(f"{path}: not a readable C3D file ({str(exc).splitlines()[0] if str(exc) else exc})") \
            from None


def _value(params: Any, group: str, name: str, default: Any = None) -> Any:
    try:
        return params[group][name]["value"]
    except (KeyError, RuntimeError, TypeError):
        return default
