"""session.mcap's Foxglove channels: kickflight's records restated in Foxglove's own schemas, so Foxglove draws them.

Foxglove's 3D panel, plot presets and Log panel recognise a channel by its
schema name (``foxglove.PoseInFrame`` ...) and read the fields those schemas
define; our own ``kickflight.*`` records it only lists. ``FoxgloveChannels``
follows the same record stream ``McapLog`` writes and returns, for each
record, the Foxglove messages it makes (none for most): ``McapLog`` writes
them right after the record, under the same log time, beside it.

The schemas are Foxglove's published JSON schemas as they are
(``foxglove_schemas/``, from github.com/foxglove/foxglove-sdk
schemas/jsonschema, MIT, commit ca8a1ced; see its README). Conventions taken
from them: ``timestamp`` is ``{sec, nsec}``; a quaternion is ``{x, y, z, w}``;
enums are integers (foxglove.LogLevel, foxglove.LineType).

Frames: ``world`` is the lab frame (x forward, y left, z up, metres:
docs/CONTRACT.md, firmware_model.wire.frames); Foxglove's 3D panel is z-up
too, so positions pass unchanged. ``vehicle`` is the vehicle's body frame
(FLU), placed by ``/tf`` (world -> vehicle). Every pose here is in ``world``.

Timestamps are the record's host time (the MCAP log time): Foxglove looks
transforms up by the ``timestamp`` field, so poses, transforms and scene
entities share one clock. The vehicle's own clock stays in the records' ``t``.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any, Callable, Sequence

from firmware_model.wire.frames import quat_of_yaw
from safety.profile import Fence

WORLD = "world"  # the lab frame, z up
VEHICLE = "vehicle"  # the vehicle's body frame (FLU), child of WORLD on /tf

# topic -> Foxglove schema name (the file foxglove_schemas/<name after "foxglove.">.json)
CHANNELS: dict[str, str] = {
    "/tf": "foxglove.FrameTransform",  # world -> vehicle, one per /vehicle/local_position once attitude is known
    "/vehicle/pose": "foxglove.PoseInFrame",  # /vehicle/local_position pos + the latest /vehicle/attitude q
    "/setpoint/pose": "foxglove.PoseInFrame",  # /setpoint pos + yaw
    "/mocap/pose": "foxglove.PoseInFrame",  # /mocap/state pos; orientation: identity (the bridge sends none)
    "/fence": "foxglove.SceneUpdate",  # the profile's fence and the guard's box, once, from /session
    "/reference": "foxglove.SceneUpdate",  # the placed reference path as a line strip, once, from /session
    "/log": "foxglove.Log",  # /events and /vehicle/statustext
}

# foxglove.LogLevel (Log.json): UNKNOWN 0, DEBUG 1, INFO 2, WARNING 3, ERROR 4, FATAL 5
DEBUG, INFO, WARNING, ERROR, FATAL = 1, 2, 3, 4, 5
# MAV_SEVERITY (MAVLink common.xml: EMERGENCY 0, ALERT 1, CRITICAL 2, ERROR 3, WARNING 4, NOTICE 5, INFO 6,
# DEBUG 7) -> LogLevel. PX4 says a failsafe or a refused arm at CRITICAL: an error, not the end of the process.
_SEVERITY_LEVEL = (FATAL, FATAL, ERROR, ERROR, WARNING, INFO, INFO, DEBUG)
LINE_STRIP, LINE_LIST = 0, 2  # foxglove.LineType (SceneUpdate.json)

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_FENCE_RGBA = (0.9, 0.2, 0.2, 1.0)  # red: the box the vehicle must never leave
_GUARD_RGBA = (1.0, 0.7, 0.1, 1.0)  # amber: the box every setpoint stays in (fence minus margin)
_REFERENCE_RGBA = (0.2, 0.6, 1.0, 1.0)


def schema_data(name: str) -> bytes:
    """Return the JSON schema of Foxglove schema ``name`` (e.g. ``foxglove.Log``): its published structure."""
    return resources.files("hil.rundir").joinpath("foxglove_schemas", name.split(".", 1)[1] + ".json").read_bytes()


def stamp(wall_ns: int) -> dict[str, int]:
    """Return a Foxglove time ({sec, nsec}) of ``wall_ns`` (ns since the Unix epoch)."""
    sec, nsec = divmod(int(wall_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def quat(wxyz: Sequence[float]) -> dict[str, float]:
    """Return a foxglove.Quaternion of a kickflight quaternion (w, x, y, z)."""
    w, x, y, z = (float(c) for c in wxyz)
    return {"x": x, "y": y, "z": z, "w": w}


def vec3(xyz: Sequence[float]) -> dict[str, float]:
    """Return a foxglove.Vector3 / Point3 of a lab-frame 3-vector (m)."""
    return {"x": float(xyz[0]), "y": float(xyz[1]), "z": float(xyz[2])}


def _pose_in_world(wall_ns: int, pos: Sequence[float], q: dict[str, float]) -> dict[str, Any]:
    return {"timestamp": stamp(wall_ns), "frame_id": WORLD, "pose": {"position": vec3(pos), "orientation": q}}


def log_level_of_severity(severity: int) -> int:
    """Return the foxglove.LogLevel of a MAVLink MAV_SEVERITY (0 EMERGENCY .. 7 DEBUG); out of range: INFO."""
    return _SEVERITY_LEVEL[severity] if 0 <= severity < len(_SEVERITY_LEVEL) else INFO


def log_level_of_event(kind: str, text: str) -> int:
    """Return the foxglove.LogLevel of a /events record (hil.fly.outputs.FlyOutputs.log classifies the lines)."""
    if kind == "failsafe" or "ABORTED" in text or text.startswith("error:"):
        return ERROR
    if any(word in text for word in ("warning", "refused", "not reached", "force disarm")):
        return WARNING
    return INFO


def _log(wall_ns: int, level: int, message: str, name: str) -> dict[str, Any]:
    # file and line are required by Log.json: these lines come from a session, not from a source line
    return {"timestamp": stamp(wall_ns), "level": level, "message": message, "name": name, "file": "", "line": 0}


def _rgba(c: tuple[float, float, float, float]) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _line(kind: int, points: list[dict[str, float]], rgba: tuple[float, float, float, float],
          thickness_px: float) -> dict[str, Any]:
    return {"type": kind, "pose": {"position": vec3((0.0, 0.0, 0.0)), "orientation": dict(_IDENTITY)},
            "thickness": thickness_px, "scale_invariant": True, "points": points, "color": _rgba(rgba),
            "colors": [], "indices": []}


def box_edges(lo: Sequence[float], hi: Sequence[float]) -> list[dict[str, float]]:
    """Return the 12 edges of the axis-aligned box ``lo``..``hi`` as 24 points (a LINE_LIST)."""
    corners = [(x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    edges = [(a, b) for i, a in enumerate(corners) for b in corners[i + 1:]
             if sum(1 for u, v in zip(a, b, strict=True) if u != v) == 1]  # corners that differ along one axis only
    return [vec3(p) for edge in edges for p in edge]


def _entity(wall_ns: int, entity_id: str, lines: list[dict[str, Any]], meta: dict[str, str]) -> dict[str, Any]:
    # lifetime 0: kept until replaced; frame_locked: drawn with the newest world transform, so the box stays put
    # in a view that follows the vehicle (the entity's timestamp precedes every /tf)
    return {"timestamp": stamp(wall_ns), "frame_id": WORLD, "id": entity_id, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": True, "metadata": [{"key": k, "value": v} for k, v in meta.items()], "arrows": [],
            "cubes": [], "spheres": [], "cylinders": [], "lines": lines, "triangles": [], "texts": [], "models": []}


def fence_scene(wall_ns: int, fence: dict[str, Any]) -> dict[str, Any]:
    """Return the /fence SceneUpdate of a /session ``fence`` record: the fence, and the guard's box when it differs."""
    box = Fence(min=tuple(fence["min"]), max=tuple(fence["max"]), margin=float(fence["margin"]))
    entities = [_entity(wall_ns, "fence", [_line(LINE_LIST, box_edges(box.min, box.max), _FENCE_RGBA, 2.0)],
                        {"what": "the profile's fence: the vehicle never leaves it"})]
    if box.margin > 0.0:
        entities.append(_entity(wall_ns, "guard", [_line(LINE_LIST, box_edges(box.inner_min, box.inner_max),
                                                         _GUARD_RGBA, 1.0)],
                                {"what": f"the guard's box: setpoints stay {box.margin:g} m inside the fence"}))
    return {"deletions": [], "entities": entities}


def reference_scene(wall_ns: int, reference: Sequence[Sequence[float]]) -> dict[str, Any]:
    """Return the /reference SceneUpdate of a /session ``reference`` ([t, x, y, z] rows): the path as a line strip."""
    points = [vec3(row[1:4]) for row in reference]
    return {"deletions": [], "entities": [
        _entity(wall_ns, "reference", [_line(LINE_STRIP, points, _REFERENCE_RGBA, 1.5)],
                {"what": "the placed reference path (the setpoints the replay sends)"})]}


class FoxgloveChannels:
    """Turns kickflight records into Foxglove messages; holds the latest attitude (poses pair it with positions)."""

    def __init__(self) -> None:
        self._q: dict[str, float] | None = None  # the newest /vehicle/attitude, as a foxglove.Quaternion
        self._made: dict[str, Callable[[int, dict[str, Any]], list[tuple[str, dict[str, Any]]]]] = {
            "/vehicle/attitude": self._attitude, "/vehicle/local_position": self._position,
            "/setpoint": self._setpoint, "/mocap/state": self._mocap, "/session": self._session,
            "/events": self._event, "/vehicle/statustext": self._statustext}

    def messages(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        """Return the (Foxglove topic, message) pairs the record ``doc`` on ``topic`` makes (often none)."""
        made = self._made.get(topic)
        return made(wall_ns, doc) if made is not None else []

    def _attitude(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        self._q = quat(doc["q"])
        return []

    def _position(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        if self._q is None:  # no attitude yet: a pose without one would be made up
            return []
        tf = {"timestamp": stamp(wall_ns), "parent_frame_id": WORLD, "child_frame_id": VEHICLE,
              "translation": vec3(doc["pos"]), "rotation": dict(self._q)}
        return [("/tf", tf), ("/vehicle/pose", _pose_in_world(wall_ns, doc["pos"], dict(self._q)))]

    def _setpoint(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        yaw = float(doc.get("yaw") or 0.0)
        return [("/setpoint/pose", _pose_in_world(wall_ns, doc["pos"], quat(quat_of_yaw(yaw))))]

    def _mocap(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        return [("/mocap/pose", _pose_in_world(wall_ns, doc["pos"], dict(_IDENTITY)))]

    def _session(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        out = [("/fence", fence_scene(wall_ns, doc["fence"]))]
        if doc.get("reference"):
            out.append(("/reference", reference_scene(wall_ns, doc["reference"])))
        return out

    def _event(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        text = str(doc["text"])
        return [("/log", _log(wall_ns, log_level_of_event(str(doc["kind"]), text), text, "kickflight"))]

    def _statustext(self, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
        level = log_level_of_severity(int(doc.get("severity", 6)))
        return [("/log", _log(wall_ns, level, str(doc["text"]), "vehicle"))]


def encode(doc: dict[str, Any]) -> bytes:
    """Return the JSON bytes of a Foxglove message (finite numbers only: JSON has no NaN)."""
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
