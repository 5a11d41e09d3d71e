"""Kinovea CSV export of trajectories (File > Export to spreadsheet > CSV trajectories).

Layout, as Kinovea's ``ExporterCSVTrajectory`` writes it: one table indexed by
time, every cell quoted, one X and one Y column per tracked point::

    "Time","Trajectory 1/0/X","Trajectory 1/0/Y","Knee/0/X","Knee/0/Y"
    "0","312.5","208"
    "0.0333","313","207.5"

Cells are separated by the system list separator: ``,`` or, where the decimal
separator is a comma, ``;`` (then ``"0,0333"``). An untracked frame is an
empty cell. The point is named by the part before ``/0``. Older versions
wrote ``Name - X`` style headers, also accepted.

Time: Kinovea writes its time format of choice (seconds, milliseconds or
frames), so we use the time column only for frame order and spacing: frame
numbers are the times divided by the median time step; ``--fps`` makes them
seconds again.

Coordinates: export in image space (Kinovea's default "image" export space:
pixels, y down), so ``--m-per-px`` or ``--calib-*`` apply as for every other
tool. A world-space export is already calibrated and y up; it would come out
mirrored in z, so re-export in image space.
"""

from __future__ import annotations

import csv
import re

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, choose_point, parse_float, read_text

_AXIS = re.compile(r"^(?P<name>.+?)(?:/(?P<key>[^/]*))?\s*(?:/|\s-\s|\s|_)(?P<axis>[XYxy])(?:\s*\(.*\))?$")


def _columns(header: list[str], path: str) -> dict[str, dict[str, int]]:
    points: dict[str, dict[str, int]] = {}
    for i, cell in enumerate(header[1:], start=1):
        m = _AXIS.match(cell.strip())
        if not m:
            raise InputError(f"{path}:1: column {i + 1} {cell.strip()!r} is not a 'NAME/0/X' or 'NAME/0/Y' column")
        name = m.group("name").strip()
        if m.group("key") not in (None, "0"):
            name = f"{name}/{m.group('key')}"
        slot = points.setdefault(name, {})
        axis = m.group("axis").lower()
        if axis in slot:
            raise InputError(f"{path}:1: point {name!r} has two {axis.upper()} columns")
        slot[axis] = i
    return points


def read(path: str, point: str | None) -> PointTrack:
    """Return the track of ``point`` (default: the only / the ankle trajectory) from a Kinovea CSV export."""
    text = read_text(path, "a Kinovea CSV export")
    lines = [ln for ln in text.splitlines()]
    while lines and not lines[-1].strip():
        lines.pop()
    first = lines[0]
    sep = ";" if first.count(";") > first.count(",") else ","
    decimal_comma = sep == ";"
    rows = list(csv.reader(lines, delimiter=sep))
    header = [c.strip() for c in rows[0]]
    if not header or not header[0].lower().startswith("time"):
        raise InputError(f"{path}:1: expected a Kinovea header starting with \"Time\", got {first.strip()[:50]!r}")
    if len(header) < 3:
        raise InputError(f"{path}:1: no trajectory columns after Time")
    points = _columns(header, path)
    chosen = choose_point(list(points), point, path)
    slot = points[chosen]
    if set(slot) != {"x", "y"}:
        raise InputError(f"{path}:1: point {chosen!r} needs both an X and a Y column")
    if len(rows) < 2:
        raise InputError(f"{path}:1: no data rows after the header")
    times, us, vs, where = [], [], [], []
    for j, row in enumerate(rows[1:], start=2):
        w = f"{path}:{j}"
        if not row or all(c.strip() == "" for c in row):
            raise InputError(f"{w}: empty line")
        if len(row) != len(header):
            raise InputError(f"{w}: expected {len(header)} columns like the header, got {len(row)}")
        tm = parse_float(row[0], w, "Time", decimal_comma)
        if np.isnan(tm):
            raise InputError(f"{w}: Time: missing")
        times.append(tm)
        us.append(parse_float(row[slot["x"]], w, f"{chosen}/X", decimal_comma))
        vs.append(parse_float(row[slot["y"]], w, f"{chosen}/Y", decimal_comma))
        where.append(w)
    tarr = np.asarray(times)
    steps = np.diff(tarr)
    if steps.size and np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise InputError(f"{where[k]}: Time {times[k]:g} does not follow {times[k - 1]:g}; time must increase")
    step = float(np.median(steps)) if steps.size else 1.0
    rel = (tarr - tarr[0]) / step
    frames = np.rint(rel).astype(np.int64)
    off = np.abs(rel - frames) > 0.25
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise InputError(f"{where[k]}: Time {times[k]:g} is not on the frame grid (step {step:g}); uneven frame times")
    return PointTrack(path=path, tool="kinovea", point=chosen, frame=frames, u=np.asarray(us), v=np.asarray(vs),
                      confidence=None, where=where)
