"""OSP Tracker data export (File > Export > Data..., or a copied data table), tab, comma or semicolon separated.

Layout: a line naming each track over its columns, then the column names, then
one row per step::

    mass A
    t	x	y
    0.000E0	-1.203E-1	4.551E-2
    3.337E-2	-1.195E-1	4.602E-2

Several tracks sit side by side (``ankle\t\t\tknee\t\t``, then
``t\tx\ty\tt\tx\ty``); ``--point`` picks one by name (default: the only one,
else the one named like "ankle"). The name line may be absent (one track).
Column names may carry units (``x (cm)``); empty cells are unmarked steps.

Units, honestly: Tracker exports *world* coordinates, not pixels. Its y axis
already points up (no flip here), its origin is wherever the user put the
axes, and its length unit is whatever the calibration stick said (pixels if
uncalibrated). So ``--m-per-px K`` means metres per Tracker unit for this
format: 1 for a stick calibrated in metres, 0.01 for centimetres, the
pixel size if uncalibrated. Time comes from the ``t`` column (Tracker's clip
settings); each t must fall on a frame of ``--fps`` (we check, so a wrong
``--fps`` is refused instead of silently warping time).
"""

from __future__ import annotations

import csv
import re

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, choose_point, parse_float, read_text

_NAME = re.compile(r"^\s*([A-Za-z]\w*)\s*(?:\((?P<unit>[^)]*)\))?\s*$")


def _split(line: str) -> tuple[str, bool]:
    """Return the delimiter of a Tracker export line and whether decimals use commas."""
    if "\t" in line:
        return "\t", False
    if line.count(";") > line.count(","):
        return ";", True
    return ",", False


def read(path: str, point: str | None, fps: float) -> PointTrack:
    """Return the track ``point`` of an OSP Tracker data export, with frames from its t column and ``fps``."""
    text = read_text(path, "an OSP Tracker data export")
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    # the header is the first line naming a 't' column; a track-name line may precede it
    hk = next((i for i, ln in enumerate(lines[:3])
               if "t" in [c.strip().split("(")[0].strip() for c in re.split(r"[\t;,]", ln)]), None)
    if hk is None:
        raise InputError(f"{path}:1: no Tracker column header with a 't' column (expected e.g. 't<TAB>x<TAB>y')")
    sep, decimal_comma = _split(lines[hk])
    rows = list(csv.reader(lines, delimiter=sep))
    header = [c.strip() for c in rows[hk]]
    names_row = [c.strip() for c in rows[hk - 1]] if hk >= 1 else []
    # a track occupies the columns from its 't' to the next 't'
    starts = [i for i, c in enumerate(header) if (m := _NAME.match(c)) and m.group(1) == "t"]
    tracks: dict[str, dict[str, int]] = {}
    unit = "tracker unit"
    for n_, s in enumerate(starts):
        end = starts[n_ + 1] if n_ + 1 < len(starts) else len(header)
        name = next((names_row[i] for i in range(s, min(end, len(names_row))) if names_row[i]),
                    "") or (f"track {n_ + 1}" if len(starts) > 1 else "track")
        cols: dict[str, int] = {}
        for i in range(s, end):
            m = _NAME.match(header[i])
            if m and m.group(1) in ("t", "x", "y"):
                cols[m.group(1)] = i
                if m.group(1) == "x" and m.group("unit"):
                    unit = m.group("unit").strip()
        if name in tracks:
            raise InputError(f"{path}:{hk}: two tracks named {name!r}")
        tracks[name] = cols
    chosen = choose_point(list(tracks), point, path)
    cols = tracks[chosen]
    for need in ("t", "x", "y"):
        if need not in cols:
            raise InputError(f"{path}:{hk + 1}: track {chosen!r} has no {need!r} column (export t, x and y)")
    if len(rows) <= hk + 1:
        raise InputError(f"{path}:{hk + 1}: no data rows after the header")
    frames, us, vs, where = [], [], [], []
    for j, row in enumerate(rows[hk + 1 :], start=hk + 2):
        w = f"{path}:{j}"
        if not row or all(c.strip() == "" for c in row):
            raise InputError(f"{w}: empty line")
        if len(row) > len(header):
            raise InputError(f"{w}: {len(row)} columns, more than the header's {len(header)}")
        row = row + [""] * (len(header) - len(row))
        t = parse_float(row[cols["t"]], w, f"{chosen}.t", decimal_comma)
        if np.isnan(t):
            continue  # a row of another track's steps: this track has no step here
        f = t * fps
        if abs(f - round(f)) > 0.25:
            raise InputError(f"{w}: {chosen}.t: {t:g} s is not on a frame of --fps {fps:g} (frame {f:.2f}); "
                             "check --fps")
        frames.append(int(round(f)))
        us.append(parse_float(row[cols["x"]], w, f"{chosen}.x", decimal_comma))
        vs.append(parse_float(row[cols["y"]], w, f"{chosen}.y", decimal_comma))
        where.append(w)
    if not frames:
        raise InputError(f"{path}: track {chosen!r} has no steps")
    return PointTrack(path=path, tool="tracker", point=chosen, frame=np.asarray(frames), u=np.asarray(us),
                      v=np.asarray(vs),
                      confidence=None, where=where, v_up=True, unit=unit)
