"""OpenPose per-frame JSON (``--write_json DIR``): one ``*_keypoints.json`` per video frame, BODY_25 model.

Each file: ``{"version": 1.3, "people": [{"pose_keypoints_2d": [x0, y0, c0, x1, y1, c1, ...], ...}]}``
with 25 (x, y, confidence) triples in BODY_25 order (x, y image pixels, y
down; an undetected keypoint is 0, 0, 0). The frame number is the number in
the file name (``video_000000000012_keypoints.json``). We take ``people[0]``
(the paper's videos show one infant); a frame with nobody detected is a
missing frame. BODY_25 has two ankles (RAnkle 11, LAnkle 14), so the default
point is ambiguous: pass ``--point RAnkle`` or ``--point LAnkle``.
"""

from __future__ import annotations

import json
import re
from itertools import pairwise
from pathlib import Path

import numpy as np

from trajectories.errors import InputError
from trajectories.importers.track import PointTrack, choose_point, read_text

# OpenPose doc/02_output.md, "Pose Output Format (BODY_25)"
BODY_25 = (
    "Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
    "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
    "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel",
)
_FRAME = re.compile(r"(\d+)_keypoints\.json$")


def _frame_files(folder: Path) -> list[tuple[int, Path]]:
    files = sorted(folder.glob("*_keypoints.json"))
    if not files:
        raise InputError(f"{folder}: no *_keypoints.json files (OpenPose --write_json output)")
    out = []
    for f in files:
        m = _FRAME.search(f.name)
        if not m:
            raise InputError(f"{f}: no frame number before _keypoints.json in the file name")
        out.append((int(m.group(1)), f))
    out.sort()
    for (a, fa), (b, fb) in pairwise(out):
        if a == b:
            raise InputError(f"{fb}: frame {b} also in {fa.name}")
    return out


def read(path: str, point: str | None) -> PointTrack:
    """Return the BODY_25 keypoint ``point`` of people[0] over an OpenPose JSON folder."""
    folder = Path(path)
    if not folder.exists():
        raise InputError(f"{path}: no such folder")
    if not folder.is_dir():
        raise InputError(f"{path}: openpose expects the folder of per-frame *_keypoints.json files")
    chosen = choose_point(BODY_25, point, path)
    j = BODY_25.index(chosen)
    frames, us, vs, cs, where = [], [], [], [], []
    for frame, f in _frame_files(folder):
        text = read_text(str(f), "an OpenPose JSON file")
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{f}:{exc.lineno}: not valid JSON: {exc.msg}") from None
        if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
            raise InputError(f"{f}: people: missing or not a list (not OpenPose keypoints JSON)")
        frames.append(frame)
        where.append(str(f))
        if not doc["people"]:
            us.append(np.nan)
            vs.append(np.nan)
            cs.append(0.0)
            continue
        person = doc["people"][0]
        kp = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(kp, list):
            raise InputError(f"{f}: people[0].pose_keypoints_2d: missing or not a list")
        if len(kp) != 3 * len(BODY_25):
            raise InputError(f"{f}: people[0].pose_keypoints_2d: {len(kp)} values, BODY_25 has {3 * len(BODY_25)} (x, "
                             "y, c per keypoint)")
        x, y, c = kp[3 * j : 3 * j + 3]
        for name, val in (("x", x), ("y", y), ("c", c)):
            if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
                raise InputError(f"{f}: people[0].pose_keypoints_2d[{3 * j + 'xyc'.index(name)}] ({chosen}.{name}): "
                                 f"{val!r} is not a finite number")
        if not 0.0 <= c <= 1.0:
            raise InputError(f"{f}: people[0].pose_keypoints_2d[{3 * j + 2}] ({chosen}.c): {c} is outside 0..1")
        undetected = c == 0 and x == 0 and y == 0
        us.append(np.nan if undetected else float(x))
        vs.append(np.nan if undetected else float(y))
        cs.append(float(c))
    return PointTrack(path=path, tool="openpose", point=chosen, frame=np.asarray(frames), u=np.asarray(us),
                      v=np.asarray(vs),
                      confidence=np.asarray(cs), where=where)
