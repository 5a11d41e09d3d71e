"""DeepLabCut CSV (``*DLC_*.csv`` from ``analyze_videos(save_as_csv=True)``, or labelled ``CollectedData_*.csv``).

Layout (pandas MultiIndex columns written by DeepLabCut)::

    scorer,DLC_resnet50_kicksJan1shuffle1_100000,DLC_resnet50_...,DLC_resnet50_...
    bodyparts,ankle,ankle,ankle
    coords,x,y,likelihood
    0,312.4,208.1,0.998

Multi-animal projects add an ``individuals`` row after ``scorer``; the point
is then named ``individual/bodypart``. DeepLabCut 3D's triangulated CSV has
``x,y,z`` coords per body part (no likelihood), in camera 1's frame (x right,
y down, z away from the camera) and the calibration's unit: ``--axes`` picks
the plane of motion (default ``x,-y``: the image plane, up) and ``--m-per-px``
gives metres per unit; the third axis's range is kept in the metadata. Three axes
(``--axes x,z,-y``: horizontal, lateral, up) import the body part in 3D (a CSV v2
trajectory; the default stays the planar ``x,-y``). Labelled data has ``x,y`` only (no
likelihood: confidence 1) and may have 1-3 index columns (image paths).
Coordinates are image pixels, y down. Empty cells (unlabelled) are missing.
"""

from __future__ import annotations

import csv
import re

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, choose_point, parse_axes_any, parse_float, read_text

_HEADER_NAMES = ("scorer", "individuals", "bodyparts", "coords")


AXES_3D = "x,-y"  # DeepLabCut 3D: camera 1's frame, y down: the image plane, up


def read(path: str, point: str | None, axes: str | None = None) -> tuple[PointTrack, dict[str, str]]:
    """Return the track of ``point`` (default: the only / the ankle body part) in a DeepLabCut CSV, and the
    metadata of a 3D file (its plane and what the marker did off it; empty for 2D)."""
    text = read_text(path, "a DeepLabCut CSV")
    rows = list(csv.reader(text.splitlines()))
    k, width, first, columns = _header(rows, path)
    chosen = choose_point(list(columns), point, path)
    slot = columns[chosen]
    if "x" not in slot or "y" not in slot:
        raise InputError(f"{path}:{k}: body part {chosen!r} lacks an x or y column")
    three_d = "z" in slot
    if axes is not None and not three_d:
        raise InputError(f"--axes: {path} is 2D (coords x, y): its plane is the image's")
    picked = parse_axes_any(axes or AXES_3D) if three_d else [(0, 1.0), (1, 1.0)]
    (h, hs), (vax, vs_) = picked[0], picked[-1]
    lateral = picked[1] if len(picked) == 3 else None  # 3D: (axis, sign) of the lateral y
    off = lateral[0] if lateral is not None else ({0, 1, 2} - {h, vax}).pop()
    names = ("x", "y", "z")

    data = rows[k:]
    if not data:
        raise InputError(f"{path}:{k}: no data rows after the header")
    frames, us, vs, cs, where, offs = [], [], [], [], [], []
    for j, row in enumerate(data):
        line = k + 1 + j
        w = f"{path}:{line}"
        if not row or all(c.strip() == "" for c in row):
            raise InputError(f"{w}: empty line")
        if len(row) != width:
            raise InputError(f"{w}: expected {width} columns like the header, got {len(row)}")
        index = row[0].strip() if first == 1 else "/".join(c.strip() for c in row[:first])
        if re.fullmatch(r"\d+", index):
            frames.append(int(index))
        elif first == 1 and re.fullmatch(r"-?\d+(\.\d*)?([eE][-+]?\d+)?", index):
            raise InputError(f"{w}: frame index {index!r} is not a whole non-negative number")
        else:  # labelled images: the row order is the frame order
            frames.append(j)
        us.append(hs * parse_float(row[slot[names[h]]], w, f"{chosen}.{names[h]}"))
        vs.append(vs_ * parse_float(row[slot[names[vax]]], w, f"{chosen}.{names[vax]}"))
        if three_d:  # the lateral axis of a 3D import, else the one off the plane
            offs.append(parse_float(row[slot[names[off]]], w, f"{chosen}.{names[off]}"))
        if "likelihood" in slot:
            lik = parse_float(row[slot["likelihood"]], w, f"{chosen}.likelihood")
            if np.isfinite(lik) and not 0.0 <= lik <= 1.0:
                raise InputError(f"{w}: {chosen}.likelihood: {lik} is outside 0..1")
            cs.append(0.0 if np.isnan(lik) else lik)
        where.append(w)
    conf = np.asarray(cs) if "likelihood" in slot else None
    lat = None if lateral is None else lateral[1] * np.asarray(offs, dtype=np.float64)
    track = PointTrack(path=path, tool="dlc", point=chosen, frame=np.asarray(frames), u=np.asarray(us),
                       v=np.asarray(vs), confidence=conf, where=where, v_up=three_d, unit="unit" if three_d else "px",
                       w=lat)
    if not three_d:
        return track, {}
    if lateral is not None:
        return track, {"dlc_axes": str(axes)}
    o = np.asarray(offs)
    o = o[np.isfinite(o)]
    meta = {"dlc_axes": axes or AXES_3D, "off_plane_axis": names[off]}
    if o.size:
        meta["off_plane_range_units"] = f"{float(np.ptp(o)):.6g}"
    return track, meta


def _header(rows: list[list[str]], path: str) -> tuple[int, int, int, dict[str, dict[str, int]]]:
    """Return (the first data row, the width, the first coordinate column, body part -> coord -> column)."""
    head: dict[str, list[str]] = {}
    k = 0
    while k < len(rows) and rows[k] and rows[k][0].strip().lower() in _HEADER_NAMES:
        head[rows[k][0].strip().lower()] = [c.strip() for c in rows[k]]
        k += 1
    for name in ("scorer", "bodyparts", "coords"):
        if name not in head:
            before = _HEADER_NAMES[: _HEADER_NAMES.index(name)]
            line = 1 + sum(1 for h in before if h in head)  # where the row should have been
            raise InputError(f"{path}:{line}: missing the DeepLabCut header row {name!r} (expected scorer, bodyparts, "
                             "coords rows)")
    coords, parts = head["coords"], head["bodyparts"]
    individuals = head.get("individuals")
    width = len(coords)
    for name, row in head.items():
        if len(row) != width:
            raise InputError(f"{path}:{list(head).index(name) + 1}: header row {name!r} has {len(row)} columns, coords "
                             f"has {width}")
    first = next((i for i, c in enumerate(coords) if c in ("x", "y", "z", "likelihood")), None)
    if first is None:
        raise InputError(f"{path}:{k}: coords row names no x, y or likelihood column")
    columns: dict[str, dict[str, int]] = {}
    for i in range(first, width):
        c = coords[i]
        if c not in ("x", "y", "z", "likelihood"):
            raise InputError(f"{path}:{k}: coords column {i + 1}: {c!r} is not x, y, z or likelihood")
        name = parts[i] if not individuals or individuals[i] in ("", "single") else f"{individuals[i]}/{parts[i]}"
        if not name:
            raise InputError(f"{path}:{k - 1}: bodyparts column {i + 1} is empty")
        slot = columns.setdefault(name, {})
        if c in slot:
            raise InputError(f"{path}:{k}: body part {name!r} has two {c!r} columns")
        slot[c] = i
    return k, width, first, columns
