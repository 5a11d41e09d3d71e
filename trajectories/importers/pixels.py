"""Plain pixel CSV: a header ``frame,x,y`` (optionally a fourth column ``confidence``), one row per frame.

::

    frame,x,y
    0,312.5,208.0
    1,313.0,207.5

``frame`` is a whole video frame number (gaps are missing frames), ``x, y``
image pixels with y down; an empty x/y cell is a missing point. The file
holds one unnamed point, so ``--point`` does not apply.
"""

from __future__ import annotations

import csv
import re

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, parse_float, read_text

_CONFIDENCE = ("confidence", "likelihood", "c", "p")


def read(path: str, point: str | None) -> PointTrack:
    """Return the one track of a ``frame,x,y`` pixel CSV."""
    if point is not None:
        raise InputError(f"--point: a pixels file holds one unnamed point; drop --point {point!r}")
    text = read_text(path, "a frame,x,y pixel CSV")
    rows = list(csv.reader(text.splitlines()))
    while rows and not any(c.strip() for c in rows[-1]):
        rows.pop()
    header = [c.strip().lower() for c in rows[0]]
    if header[:3] != ["frame", "x", "y"] or len(header) > 4 or (len(header) == 4 and header[3] not in _CONFIDENCE):
        raise InputError(f"{path}:1: header must be 'frame,x,y' or 'frame,x,y,confidence', got "
                         f"{','.join(rows[0])[:60]!r}")
    width = len(header)
    if len(rows) < 2:
        raise InputError(f"{path}:1: no data rows after the header")
    frames, us, vs, cs, where = [], [], [], [], []
    for j, row in enumerate(rows[1:], start=2):
        w = f"{path}:{j}"
        if not row or all(c.strip() == "" for c in row):
            raise InputError(f"{w}: empty line")
        if len(row) != width:
            raise InputError(f"{w}: expected {width} columns ({','.join(header)}), got {len(row)}")
        cell = row[0].strip()
        if not re.fullmatch(r"\d+", cell):
            raise InputError(f"{w}: frame: {cell[:20]!r} is not a whole non-negative frame number")
        frames.append(int(cell))
        us.append(parse_float(row[1], w, "x"))
        vs.append(parse_float(row[2], w, "y"))
        if width == 4:
            c = parse_float(row[3], w, header[3])
            if np.isfinite(c) and not 0.0 <= c <= 1.0:
                raise InputError(f"{w}: {header[3]}: {c} is outside 0..1")
            cs.append(0.0 if np.isnan(c) else c)
        where.append(w)
    return PointTrack(path=path, tool="pixels", point="point", frame=np.asarray(frames), u=np.asarray(us),
                      v=np.asarray(vs),
                      confidence=np.asarray(cs) if width == 4 else None, where=where)
