"""session.mcap's Foxglove channels: Foxglove's own schemas, what they draw, and the layout that opens them.

The flights that check a real session's Foxglove channels are test_fly_in_process.py (in process) and
test_fly_observe.py (the emulator over UDP, with and without the mocap bridge); here the rules they rely on.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from foxglove_check import check_poses, read_session, violations

from hil.rundir import foxglove
from hil.rundir.mcap_log import SCHEMAS, McapLog, read_records

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_798_000_000_123_456_789  # ns since the Unix epoch
FENCE = {"min": [-1.0, -1.5, 0.2], "max": [1.0, 1.5, 2.0], "margin": 0.1}
SESSION = {"trajectory": "S3-T3", "controller": "pid", "mode": "position", "vehicle": "emulated", "fence": FENCE,
           "reference": [[0.0, 0.0, 0.0, 1.0], [0.033, 0.01, 0.0, 1.02], [0.067, 0.02, 0.0, 1.05]]}


def _session_file(path: Path) -> McapLog:
    """Write a short session as hil.fly.tap would (records in its order), through McapLog."""
    log = McapLog(path)
    log.record("/session", T0, SESSION)
    log.record("/vehicle/local_position", T0 + 1, {"t": 0.5, "pos": [0.0, 0.0, 0.0], "vel": [0.0, 0.0, 0.0]})
    q = [math.cos(0.2), 0.0, 0.0, math.sin(0.2)]  # 0.4 rad of yaw
    for k in range(5):
        wall = T0 + 10_000_000 * (k + 1)
        log.record("/setpoint", wall, {"t": 1 + k / 30, "pos": [0.01 * k, 0.0, 1.0], "vel": None, "acc": None,
                                       "yaw": 0.4})
        log.record("/vehicle/attitude", wall + 1, {"t": 1 + k / 30, "q": q})
        log.record("/vehicle/local_position", wall + 2, {"t": 1 + k / 30, "pos": [0.01 * k, 0.001, 0.99],
                                                         "vel": [0.3, 0.0, 0.0]})
        log.record("/mocap/state", wall + 3, {"t": 1 + k / 30, "pos": [0.01 * k, 0.002, 0.98], "vel": None})
    log.record("/vehicle/statustext", T0 + 90_000_000, {"severity": 2, "text": "Failsafe activated"})
    log.record("/events", T0 + 91_000_000, {"t": 1.2, "kind": "phase", "text": "fly: hold (host +5.0 s)"})
    log.record("/events", T0 + 92_000_000, {"t": None, "kind": "end", "text": "fly: ABORTED: a failsafe"})
    log.close()
    return log


def test_a_session_file_has_every_foxglove_channel_with_foxgloves_schema_and_the_records_numbers(tmp_path):
    path = tmp_path / "session.mcap"
    _session_file(path)
    messages = read_session(path)  # every Foxglove message validated against its channel's schema record
    counts = check_poses(messages)  # same numbers as the record before it, frame world, stamped with its log time
    # no pose before the first attitude: the first local position has none to pair with
    assert counts == {"/fence": 1, "/reference": 1, "/setpoint/pose": 5, "/tf": 5, "/vehicle/pose": 5,
                      "/mocap/pose": 5, "/log": 3}
    names = {topic: name for topic, name, _, _ in messages}
    assert {t: names[t] for t in foxglove.CHANNELS} == foxglove.CHANNELS
    assert {names[t] for t in SCHEMAS if t in names} <= {s["title"] for s in SCHEMAS.values()}  # ours unchanged
    setpoint = next(doc for topic, _, doc, _ in messages if topic == "/setpoint/pose")
    q = setpoint["pose"]["orientation"]
    assert (q["x"], q["y"]) == (0.0, 0.0) and math.isclose(2 * math.atan2(q["z"], q["w"]), 0.4)  # yaw about z up
    logs = [(doc["level"], doc["name"], doc["message"]) for topic, _, doc, _ in messages if topic == "/log"]
    assert logs == [(foxglove.ERROR, "vehicle", "Failsafe activated"),
                    (foxglove.INFO, "kickflight", "fly: hold (host +5.0 s)"),
                    (foxglove.ERROR, "kickflight", "fly: ABORTED: a failsafe")]


def test_the_schema_records_are_the_schema_files_of_the_tree_byte_for_byte(tmp_path):
    from mcap.reader import make_reader

    path = tmp_path / "session.mcap"
    McapLog(path).close()
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    by_name = {s.name: s for s in summary.schemas.values()}
    for name in set(foxglove.CHANNELS.values()):
        published = (ROOT / "hil/rundir/foxglove_schemas" / (name.split(".")[1] + ".json")).read_bytes()
        assert by_name[name].data == published and json.loads(published)["title"] == name
    assert sum(1 for s in summary.schemas.values() if s.name == "foxglove.PoseInFrame") == 1  # shared by 3 channels


@pytest.mark.parametrize("bad, why", [
    ({"orientation": [0.0, 0.0, 0.0, 1.0]}, "is not object"),  # kickflight's (w, x, y, z) list is not Foxglove's
    ({"timestamp": {"sec": 1.5, "nsec": 0}}, "is not integer"),
    ({"timestamp": {"sec": 1, "nsec": 1_000_000_000}}, "outside"),
    ({"frame_id": None}, "is not string"),
])
def test_the_schema_check_refuses_a_pose_foxglove_could_not_read(bad, why):
    schema = json.loads(foxglove.schema_data("foxglove.PoseInFrame"))
    good = {"timestamp": foxglove.stamp(T0), "frame_id": "world",
            "pose": {"position": foxglove.vec3((0, 0, 1)), "orientation": foxglove.quat((1, 0, 0, 0))}}
    assert violations(schema, good) == []
    doc = json.loads(json.dumps(good))
    if "orientation" in bad:
        doc["pose"]["orientation"] = bad["orientation"]
    else:
        doc.update(bad)
    assert any(why in v for v in violations(schema, doc)), violations(schema, doc)
    log = json.loads(foxglove.schema_data("foxglove.Log"))
    assert violations(log, {"timestamp": foxglove.stamp(T0), "level": 7, "message": "m", "name": "n",
                            "file": "", "line": 0})  # no such LogLevel


def test_the_fence_scene_draws_the_fence_and_the_guards_box_and_only_the_fence_without_margin():
    scene = foxglove.fence_scene(T0, FENCE)
    boxes = {}
    for entity in scene["entities"]:
        (line,) = entity["lines"]
        assert line["type"] == foxglove.LINE_LIST and len(line["points"]) == 24 and entity["frame_locked"]
        xyz = [[p[a] for p in line["points"]] for a in "xyz"]
        boxes[entity["id"]] = ([min(v) for v in xyz], [max(v) for v in xyz])
        pairs = {tuple(sorted(((a["x"], a["y"], a["z"]), (b["x"], b["y"], b["z"]))))
                 for a, b in zip(line["points"][::2], line["points"][1::2], strict=True)}
        assert len(pairs) == 12  # twelve different edges
    assert boxes["fence"] == (FENCE["min"], FENCE["max"])
    lo, hi = boxes["guard"]
    assert all(math.isclose(a, b + 0.1) for a, b in zip(lo, FENCE["min"], strict=True))
    assert all(math.isclose(a, b - 0.1) for a, b in zip(hi, FENCE["max"], strict=True))
    assert [e["id"] for e in foxglove.fence_scene(T0, {**FENCE, "margin": 0.0})["entities"]] == ["fence"]


def test_mav_severities_map_to_foxglove_levels():
    levels = [foxglove.log_level_of_severity(s) for s in range(8)]
    fatal, error, warn, info, debug = foxglove.FATAL, foxglove.ERROR, foxglove.WARNING, foxglove.INFO, foxglove.DEBUG
    assert levels == [fatal, fatal, error, error, warn, info, info, debug]
    assert foxglove.log_level_of_event("log", "fly: HOLD refused by the vehicle: DENIED: landing instead") == warn
    assert foxglove.log_level_of_event("failsafe", "fly: failsafe: mocap lost") == error


def test_a_nan_or_a_short_record_loses_its_foxglove_message_never_the_record(tmp_path):
    path = tmp_path / "session.mcap"
    log = McapLog(path)
    log.record("/setpoint", T0, {"t": 1.0, "pos": [float("nan"), 0.0, 1.0], "vel": None, "acc": None, "yaw": 0.0})
    log.record("/session", T0 + 1, {"trajectory": "x", "fence": {"min": [0, 0, 0]}})  # no max: no scene
    log.record("/setpoint", T0 + 2, {"t": 1.1, "pos": [0.0, 0.0, 1.0], "vel": None, "acc": None, "yaw": 0.0})
    log.close()
    assert log.skipped == {"/setpoint/pose": 1, "/session": 1}
    topics = [topic for topic, _, _ in read_records(path)]
    assert topics == ["/setpoint", "/session", "/setpoint", "/setpoint/pose"]


def _layout_topics(layout: dict) -> set[str]:
    cfg = layout["configById"]
    topics = set()
    for panel_id, panel in cfg.items():
        kind = panel_id.split("!")[0]
        if kind == "3D":
            topics |= set(panel["topics"])
        elif kind == "Plot":
            topics |= {re.match(r"(/[^.]+)\.", p["value"]).group(1) for p in panel["paths"]}
        elif kind == "RosOut":
            topics.add(panel["topicToRender"])
        elif kind == "RawMessages":
            topics.add(panel["topicPath"].split(".")[0])
    return topics


def _panels(node) -> set[str]:
    return {node} if isinstance(node, str) else _panels(node["first"]) | _panels(node["second"])


def test_the_foxglove_layout_shows_channels_a_session_has_and_follows_the_vehicle_frame():
    layout = json.loads((ROOT / "docs/foxglove-layout.json").read_text())
    assert _panels(layout["layout"]) == set(layout["configById"])  # every panel placed, none missing
    topics = _layout_topics(layout)
    assert topics <= set(SCHEMAS) | set(foxglove.CHANNELS), topics - set(SCHEMAS) - set(foxglove.CHANNELS)
    assert {"/fence", "/setpoint/pose", "/vehicle/pose", "/log"} <= topics
    (three_d,) = [p for k, p in layout["configById"].items() if k.startswith("3D!")]
    assert three_d["followTf"] == foxglove.VEHICLE and three_d["followMode"] == "follow-position"
    plotted = {p["value"] for k, p in layout["configById"].items() if k.startswith("Plot!") for p in p["paths"]}
    assert {f"/{w}/pose.pose.position.{a}" for w in ("vehicle", "setpoint") for a in "xz"} <= plotted
