"""session.mcap: the records of a fly session (``hil.fly.tap``) as MCAP, JSON-schema channels.

One channel per topic of ``SCHEMAS`` (message encoding ``json``,
schema encoding ``jsonschema``), so Foxglove shows every field by name and
PlotJuggler's MCAP loader plots them without a plugin. Log time is the host
clock (ns since the Unix epoch); the vehicle's own clock is each record's
``t`` field.

Written incrementally, like session.tlog: a chunk is closed and flushed at
least every ``FLUSH_S`` seconds (or when it reaches ``CHUNK_BYTES``), so a
kill -9 loses at most the chunk in progress; the summary section (index,
statistics) is written by ``close``. A file cut short by a crash has no
summary but every closed chunk is intact: ``mcap recover`` or the Python
reader's non-seeking mode reads it.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO, Mapping, Sequence

_VEC3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_VEC3_OR_NULL = {"anyOf": [_VEC3, {"type": "null"}]}
_T = {"type": "number", "description": "s, vehicle clock (time_boot_ms / 1000)"}


def _schema(title: str, props: Mapping[str, Any], required: Sequence[str]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": dict(props), "required": list(required)}


# topic -> JSON schema (MCAP channels use exactly these; Foxglove shows the titles)
SCHEMAS: dict[str, dict[str, Any]] = {
    "/setpoint": _schema("kickflight.Setpoint", {
        "t": _T, "pos": _VEC3, "vel": _VEC3_OR_NULL, "acc": _VEC3_OR_NULL,
        "yaw": {"type": "number", "description": "rad, z-up heading"}}, ("t", "pos")),
    "/flight": _schema("kickflight.FlightRow", {
        "t": {"type": "number", "description": "s from the first replayed setpoint (flight.csv t)"},
        "t_session": _T, "ref": _VEC3, "meas": _VEC3}, ("t", "ref", "meas")),
    "/vehicle/local_position": _schema("kickflight.LocalPosition", {"t": _T, "pos": _VEC3, "vel": _VEC3},
                                       ("t", "pos", "vel")),
    "/vehicle/attitude": _schema("kickflight.Attitude", {
        "t": _T, "q": {"type": "array", "items": {"type": "number"}, "description": "w, x, y, z; z-up lab frame"}},
        ("t", "q")),
    "/vehicle/heartbeat": _schema("kickflight.Heartbeat", {
        "mode": {"type": "string"}, "armed": {"type": "boolean"}, "system_status": {"type": "integer"}},
        ("mode", "armed")),
    "/vehicle/sys_status": _schema("kickflight.SysStatus", {
        "present": {"type": "integer"}, "enabled": {"type": "integer"}, "health": {"type": "integer"},
        "vision_ok": {"type": "boolean"}}, ("health",)),
    "/vehicle/landed_state": _schema("kickflight.LandedState", {
        "landed_state": {"type": "integer", "description": "MAV_LANDED_STATE"}}, ("landed_state",)),
    "/vehicle/statustext": _schema("kickflight.StatusText", {
        "severity": {"type": "integer"}, "text": {"type": "string"}}, ("text",)),
    "/mocap/state": _schema("kickflight.MocapState", {
        "t": {"type": "number", "description": "s, the bridge's source time"}, "pos": _VEC3, "vel": _VEC3_OR_NULL},
        ("t", "pos")),
    "/session": _schema("kickflight.Session", {
        "trajectory": {"type": "string"}, "controller": {"type": "string"}, "mode": {"type": "string"},
        "vehicle": {"type": "string"},
        "fence": {"type": "object", "properties": {"min": _VEC3, "max": _VEC3, "margin": {"type": "number"}}},
        "reference": {"type": "array", "description": "[t s from the first setpoint, x, y, z] of the placed path",
                      "items": {"type": "array", "items": {"type": "number"}}}},
        ("trajectory", "fence")),
    "/events": _schema("kickflight.Event", {
        "t": {"anyOf": [_T, {"type": "null"}]},
        "kind": {"type": "string", "description": "phase | log | failsafe | end | config"},
        "text": {"type": "string"}}, ("kind", "text")),
}



SESSION_MCAP = "session.mcap"
FLUSH_S = 1.0  # s between closed chunks: what a kill -9 may lose
CHUNK_BYTES = 256 * 1024  # a chunk closes earlier when it holds this much
PROFILE = ""  # no ROS profile: plain JSON channels


def _compression() -> Any:
    from mcap.writer import CompressionType  # lazy: mcap (~0.2 s to import), only when this runs

    try:
        import zstandard  # noqa: F401  (mcap compresses chunks with it when present)
    except ImportError:
        return CompressionType.NONE
    return CompressionType.ZSTD


class McapLog:
    """A hil.fly.tap sink writing ``path``; thread-safe (the tap calls it under its own lock too)."""

    def __init__(self, path: str | Path, metadata: dict[str, str] | None = None) -> None:
        from mcap.writer import Writer  # lazy: mcap (~0.2 s to import), only when this runs

        self.path = Path(path)
        fh = open(self.path, "wb")
        self._fh: BinaryIO | None = fh
        self._writer = Writer(fh, chunk_size=CHUNK_BYTES, compression=_compression())
        self._writer.start(profile=PROFILE, library="kickflight")
        if metadata:
            self._writer.add_metadata("kickflight", {k: str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            sid = self._writer.register_schema(name=schema["title"], encoding="jsonschema",
                                               data=json.dumps(schema).encode())
            self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json",
                                                                  schema_id=sid)
        self._writer.flush()
        self._lock = threading.Lock()
        self._flushed = time.monotonic()
        self._seq = 0
        self.counts: dict[str, int] = {}

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Append one message on ``topic``'s channel."""
        channel = self._channels[topic]
        data = json.dumps(doc, separators=(",", ":")).encode()
        with self._lock:
            if self._fh is None:
                return
            self._seq += 1
            self._writer.add_message(channel_id=channel, log_time=wall_ns, data=data, publish_time=wall_ns,
                                     sequence=self._seq)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            now = time.monotonic()
            if now - self._flushed >= FLUSH_S:
                self._writer.flush()  # closes the chunk and writes it out
                self._flushed = now

    def close(self) -> None:
        """Write the summary section and close the file (idempotent)."""
        with self._lock:
            if self._fh is None:
                return
            self._writer.finish()
            self._fh.close()
            self._fh = None


def read_records(path: str | Path) -> list[tuple[str, int, dict[str, Any]]]:
    """Return (topic, log time ns, record) of every message in a session.mcap, in log-time order.

    A file without its summary (the session was killed) is read up to its last whole chunk.
    """
    from mcap.exceptions import McapError  # lazy: mcap (~0.2 s to import), only when this runs
    from mcap.reader import make_reader  # lazy: mcap (~0.2 s to import), only when this runs

    out: list[tuple[str, int, dict[str, Any]]] = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        try:
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                out.append((channel.topic, message.log_time, json.loads(message.data)))
        except (McapError, EOFError, ValueError, KeyError):  # a torn tail: keep what was whole
            pass
    out.sort(key=lambda r: r[1])
    return out
