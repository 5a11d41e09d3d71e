"""Check a session.mcap's Foxglove channels as Foxglove reads them: schema names, schemas, frames, same numbers.

``jsonschema`` is not installed here, so ``violations`` checks the keywords Foxglove's published schemas use
(type, properties, required, items, oneOf/const, minimum, maximum; contentEncoding only annotates a string).
"""

from __future__ import annotations

import json
from typing import Any

from mcap.reader import make_reader

from hil.rundir.foxglove import CHANNELS

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool}


def _type_ok(kind: str, value: Any) -> bool:
    if kind in ("number", "integer"):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        return kind == "number" or isinstance(value, int)
    return isinstance(value, _TYPES[kind])


def violations(schema: dict[str, Any], value: Any, where: str = "$") -> list[str]:
    """Return where ``value`` breaks ``schema`` (empty when it conforms)."""
    if "oneOf" in schema:
        if sum(1 for option in schema["oneOf"] if not violations(option, value, where)) != 1:
            return [f"{where}: {value!r} matches not exactly one of {schema.get('title', 'oneOf')}"]
        return []
    if "const" in schema and (value != schema["const"] or isinstance(value, bool)):
        return [f"{where}: {value!r} is not {schema['const']!r}"]
    kind = schema.get("type")
    if kind is not None and not _type_ok(kind, value):
        return [f"{where}: {type(value).__name__} {value!r} is not {kind}"]
    out = []
    if "minimum" in schema and value < schema["minimum"] or "maximum" in schema and value > schema["maximum"]:
        out.append(f"{where}: {value} outside {schema.get('minimum')}..{schema.get('maximum')}")
    if kind == "object":
        out += [f"{where}: no {name!r}" for name in schema.get("required", ()) if name not in value]
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                out += violations(sub, value[name], f"{where}.{name}")
    if kind == "array":
        for k, item in enumerate(value):
            out += violations(schema["items"], item, f"{where}[{k}]")
    return out


def read_session(path) -> list[tuple[str, str, dict[str, Any], int]]:
    """Return (topic, schema name, message, log time) of every message of a complete session.mcap, in file order;
    checks on the way that every Foxglove message validates against the schema record its channel names."""
    out = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            doc = json.loads(message.data)
            if channel.topic in CHANNELS:
                assert schema.name == CHANNELS[channel.topic] and schema.encoding == "jsonschema", channel.topic
                assert channel.message_encoding == "json"
                bad = violations(json.loads(schema.data), doc)
                assert not bad, (channel.topic, bad[:5])
            out.append((channel.topic, schema.name, doc, message.log_time))
    return out


def _xyz(d: dict[str, float]) -> list[float]:
    return [d["x"], d["y"], d["z"]]


def _wxyz(d: dict[str, float]) -> list[float]:
    return [d["w"], d["x"], d["y"], d["z"]]


def _stamp_ns(doc: dict[str, Any]) -> int:
    return doc["timestamp"]["sec"] * 1_000_000_000 + doc["timestamp"]["nsec"]


def check_poses(messages: list[tuple[str, str, dict[str, Any], int]]) -> dict[str, int]:
    """Assert each Foxglove pose carries the numbers of the record it restates (the one just before it, same log
    time) in frame ``world``, stamped with that log time; return how many of each Foxglove topic there are."""
    counts: dict[str, int] = {}
    last: dict[str, tuple[dict[str, Any], int]] = {}
    for topic, _name, doc, log_ns in messages:
        if topic not in CHANNELS:
            last[topic] = (doc, log_ns)
            continue
        counts[topic] = counts.get(topic, 0) + 1
        stamped = [e["timestamp"] for e in doc["entities"]] if "entities" in doc else [doc["timestamp"]]
        assert all(s["sec"] * 1_000_000_000 + s["nsec"] == log_ns for s in stamped), (topic, doc)
        if topic == "/tf":
            src, src_ns = last["/vehicle/local_position"]
            assert (doc["parent_frame_id"], doc["child_frame_id"]) == ("world", "vehicle")
            assert src_ns == log_ns and _xyz(doc["translation"]) == src["pos"]
            assert _wxyz(doc["rotation"]) == last["/vehicle/attitude"][0]["q"]
        elif topic in ("/vehicle/pose", "/setpoint/pose", "/mocap/pose"):
            source = {"/vehicle/pose": "/vehicle/local_position", "/setpoint/pose": "/setpoint",
                      "/mocap/pose": "/mocap/state"}[topic]
            src, src_ns = last[source]
            assert doc["frame_id"] == "world" and src_ns == log_ns == _stamp_ns(doc)
            assert _xyz(doc["pose"]["position"]) == src["pos"], (topic, doc, src)
            if topic == "/vehicle/pose":
                assert _wxyz(doc["pose"]["orientation"]) == last["/vehicle/attitude"][0]["q"]
        elif topic in ("/fence", "/reference"):
            assert all(e["frame_id"] == "world" for e in doc["entities"])
    return counts
