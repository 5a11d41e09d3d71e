"""session.mcap: the records of a fly session (``hil.fly.tap``) as MCAP, JSON-schema channels.

One channel per topic of ``SCHEMAS`` (message encoding ``json``,
schema encoding ``jsonschema``), so Foxglove shows every field by name and
PlotJuggler's MCAP loader plots them without a plugin; beside them the
channels of ``hil.rundir.foxglove.CHANNELS``, the same samples in Foxglove's
own schemas (poses, the world -> vehicle transform, the fence, log lines),
which Foxglove's 3D, plot and Log panels draw as they are. Log time is the host
clock (ns since the Unix epoch); the vehicle's own clock is each record's
``t`` field.

Written incrementally, like session.tlog, by a thread of its own (``record``
only queues: encoding and compression never delay a setpoint): a chunk is
closed and flushed at least every ``FLUSH_S`` seconds (or when it reaches
``CHUNK_BYTES``), so a kill -9 loses at most the chunk in progress; the summary section (index,
statistics) is written by ``close``. A file cut short (a crash, a full
disk) is a prefix of an MCAP file without its summary: ``read_mcap`` reads
it front to back up to its last whole record (as the README's recipe does
with the mcap library's ``NonSeekingReader``), and ``complete_file``
rewrites it with its summary and index (``hil report DIR``).
"""

from __future__ import annotations

import io
import json
import os
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Mapping, Sequence

from hil.rundir import foxglove
from hil.rundir.foxglove import CHANNELS as FOXGLOVE_CHANNELS
from hil.rundir.foxglove import FoxgloveChannels
from trajectories.errors import InputError
from trajectories.files import abandon_after_write_error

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
        "vision_ok": {"type": "boolean"},
        "battery_v": {"anyOf": [{"type": "number"}, {"type": "null"}], "description": "V, SYS_STATUS.voltage_battery"},
        "battery_remaining": {"anyOf": [{"type": "integer"}, {"type": "null"}],
                              "description": "%, SYS_STATUS.battery_remaining"}}, ("health",)),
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
                      "items": {"type": "array", "items": {"type": "number"}}},
        "phases": {"type": "array", "items": {"type": "string"}, "description": "the session's phases in order"}},
        ("trajectory", "fence")),
    "/events": _schema("kickflight.Event", {
        "t": {"anyOf": [_T, {"type": "null"}]},
        "kind": {"type": "string", "description": "phase | log | failsafe | end | config"},
        "text": {"type": "string"},
        "phase": {"anyOf": [{"type": "string"}, {"type": "null"}], "description": "the phase entered (kind phase)"}},
        ("kind", "text")),
    # `hil live` only (hil.live.session): the pose stream, the kicks, the rewards and the protocol's phases
    "/pose": _schema("kickflight.PoseSample", {
        "t": {"type": "number", "description": "s, capture time on the source's clock"},
        "t_session": {"anyOf": [_T, {"type": "null"}], "description": "s, the capture instant on the session "
                      "clock (null: rejected)"},
        "frame": {"type": "integer"}, "m": {"type": "array", "items": {"type": "number"},
                                            "description": "m, camera plane (x, z)"},
        "confidence": {"type": "number"}, "accepted": {"type": "boolean"},
        "reason": {"anyOf": [{"type": "string"}, {"type": "null"}], "description": "confidence | jump (rejected)"},
        "lab": _VEC3_OR_NULL, "target": _VEC3_OR_NULL}, ("t", "frame", "m", "accepted")),
    "/kick": _schema("kickflight.Kick", {
        "t": _T, "onset_s": {"type": "number", "description": "s, source clock"},
        "detected_s": {"type": "number", "description": "s, source clock"},
        "amplitude_m": {"type": "number"}, "speed": {"type": "number", "description": "m/s at detection"},
        "phase": {"type": "string"}}, ("t", "onset_s", "amplitude_m")),
    "/reward": _schema("kickflight.Reward", {
        "t": _T, "start": _T, "height_m": {"type": "number", "description": "m flown (0: not flown)"},
        "asked_m": {"type": "number"}, "outcome": {"type": "string", "description": "flown | lowered | no room | "
                                                   "during reward"},
        "phase": {"type": "string"}}, ("t", "outcome")),
    "/live/phase": _schema("kickflight.LivePhase", {
        "t": _T, "phase": {"type": "string"}, "rule": {"type": "string"},
        "duration_s": {"anyOf": [{"type": "number"}, {"type": "null"}]},
        "amplitude_m": {"type": "number", "description": "m, the kick threshold in force"}}, ("t", "phase", "rule")),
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
        self._schema_ids: dict[str, int] = {}
        for topic, schema in SCHEMAS.items():
            self._channel(topic, schema["title"], json.dumps(schema).encode())
        for topic, name in FOXGLOVE_CHANNELS.items():  # beside ours: what Foxglove's panels draw
            self._channel(topic, name, foxglove.schema_data(name))
        self._foxglove = FoxgloveChannels()
        self._writer.flush()
        self._lock = threading.Lock()  # the file: the writer thread, and close
        self._flushed = time.monotonic()
        self._dirty = False  # messages added since the last flush
        self._seq = 0
        self.counts: dict[str, int] = {}
        self.skipped: dict[str, int] = {}  # Foxglove messages not written (a NaN, a short record), per topic
        self.error: str | None = None  # the write error that stopped the file (a full disk); what was closed stays
        self._pending: deque[tuple[str, int, dict[str, Any]]] = deque()  # records not yet written, in order
        self._wake = threading.Event()
        self._closing = False
        self._thread = threading.Thread(target=self._run, name="session.mcap writer", daemon=True)
        self._thread.start()

    def _channel(self, topic: str, schema_name: str, schema: bytes) -> None:
        sid = self._schema_ids.get(schema_name)
        if sid is None:  # one schema record per name: three channels are foxglove.PoseInFrame
            sid = self._schema_ids[schema_name] = self._writer.register_schema(name=schema_name, encoding="jsonschema",
                                                                               data=schema)
        self._channels[topic] = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid)

    def _foxglove_messages(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> list[tuple[str, bytes]]:
        """Return the encoded Foxglove messages of one record; one that cannot be made is counted, never raised
        (the record itself is written whatever happens here)."""
        try:
            made = self._foxglove.messages(topic, wall_ns, doc)
        except (KeyError, TypeError, ValueError, IndexError):  # a record short of what its schema promises
            self.skipped[topic] = self.skipped.get(topic, 0) + 1
            return []
        out = []
        for fg_topic, fg_doc in made:
            try:
                out.append((fg_topic, foxglove.encode(fg_doc)))
            except ValueError:  # a NaN: Foxglove cannot parse it; our record keeps the sample
                self.skipped[fg_topic] = self.skipped.get(fg_topic, 0) + 1
        return out

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Queue one record for the writer thread (``doc`` is not changed after: the tap's records never are).

        Encoding, the Foxglove messages and a chunk's compression cost up to milliseconds (a chunk a
        second): they run on the writer thread, never on the thread that sent a setpoint or read telemetry.
        """
        if self._closing or self._fh is None:  # closed, or stopped by a write error: nothing more is kept
            return
        self._pending.append((topic, wall_ns, doc))
        self._wake.set()

    def _run(self) -> None:
        while True:
            self._wake.wait(FLUSH_S)
            self._wake.clear()
            with self._lock:
                self._drain(chunk=self._dirty and time.monotonic() - self._flushed >= FLUSH_S)
            if self._fh is None:
                self._pending.clear()  # a write error stopped the file: what was queued is lost with it
            if self._closing and not self._pending:
                return

    def _write(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Append one message on ``topic``'s channel, then the Foxglove messages it makes (same log time)."""
        messages = [(topic, json.dumps(doc, separators=(",", ":")).encode())]
        messages += self._foxglove_messages(topic, wall_ns, doc)
        try:
            for name, data in messages:
                self._seq += 1
                self._writer.add_message(channel_id=self._channels[name], log_time=wall_ns, data=data,
                                         publish_time=wall_ns, sequence=self._seq)
                self.counts[name] = self.counts.get(name, 0) + 1
            self._dirty = True
        except OSError as exc:
            self._stop(exc)

    def _stop(self, exc: OSError) -> None:
        self.error = abandon_after_write_error(self._fh, self.path.name, exc)
        self._fh = None

    def flush(self) -> None:
        """Write every record given so far and close the chunk in progress now (as ``FLUSH_S`` does)."""
        with self._lock:  # records are taken off the queue under the lock: the rest are ours, in order
            self._drain(chunk=True)

    def _drain(self, chunk: bool) -> None:
        """Write the queued records, then (``chunk``) close the chunk and write it out; under ``_lock``."""
        while self._pending and self._fh is not None:
            self._write(*self._pending.popleft())
        if chunk and self._fh is not None:
            try:
                self._writer.flush()
            except OSError as exc:
                self._stop(exc)
            self._flushed, self._dirty = time.monotonic(), False

    def close(self) -> None:
        """Write every queued record, then the summary section, and close the file (idempotent)."""
        self._closing = True
        self._wake.set()
        if self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            if self._fh is None:
                return
            try:
                self._writer.finish()
            except OSError as exc:
                self._stop(exc)
                return
            self._fh.close()
            self._fh = None


@dataclass(frozen=True)
class McapContents:
    """The records of an MCAP file, read front to back."""

    schemas: tuple[Any, ...]  # mcap.records.Schema, in file order
    channels: tuple[Any, ...]  # mcap.records.Channel
    metadata: tuple[Any, ...]  # mcap.records.Metadata
    messages: tuple[Any, ...]  # mcap.records.Message, in file order
    complete: bool  # the footer was read; False: the writer never closed it (a crashed session)


def _decode_errors() -> tuple[type[BaseException], ...]:
    # what a damaged file makes the mcap library raise (its own errors, short or garbled fields, a bad chunk)
    from mcap.exceptions import McapError

    errors: tuple[type[BaseException], ...] = (McapError, ValueError, struct.error, LookupError)
    try:
        import zstandard
    except ImportError:
        return errors
    return (*errors, zstandard.ZstdError)


_MAGIC_BYTES = 8
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length: every MCAP record starts so
_FOOTER_OPCODE = 0x02


def _whole_records_end(fh: Any) -> int:
    """Return the length of the file's prefix made of whole records (all of it when it has its footer).

    A write cut short (kill -9, a full disk) leaves a partial last record; reading stops before it,
    so only a damaged middle is an error.
    """
    size = os.fstat(fh.fileno()).st_size
    offset = _MAGIC_BYTES
    while offset + _RECORD_HEAD.size <= size:
        fh.seek(offset)
        opcode, length = _RECORD_HEAD.unpack(fh.read(_RECORD_HEAD.size))
        if offset + _RECORD_HEAD.size + length > size:
            break
        offset += _RECORD_HEAD.size + length
        if opcode == _FOOTER_OPCODE:
            offset = size  # and the closing magic
            break
    fh.seek(0)
    return min(offset, size)


def read_mcap(path: str | Path) -> McapContents:
    """Return every record of the MCAP at ``path``; a file cut short (no summary) up to its last whole record.

    InputError naming the file when it is empty, not MCAP, or damaged before its end.
    """
    from mcap.exceptions import EndOfFile
    from mcap.records import Channel, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    got: dict[type, list[Any]] = {Schema: [], Channel: [], Metadata: [], Message: []}
    complete = False
    try:
        if path.stat().st_size == 0:
            raise InputError(f"{path}: empty file (the session wrote nothing; not an MCAP file)")
        with open(path, "rb") as fh:
            reader = StreamReader(io.BytesIO(fh.read(_whole_records_end(fh))), validate_crcs=True)
            try:
                for record in reader.records:
                    if type(record) in got:
                        got[type(record)].append(record)
                    complete = isinstance(record, Footer)
            except EndOfFile:  # cut short: what was whole is kept
                if not got[Channel] and not got[Schema]:
                    raise InputError(f"{path}: not an MCAP file or cut before its first channel") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except _decode_errors() as exc:
        raise InputError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    return McapContents(tuple(got[Schema]), tuple(got[Channel]), tuple(got[Metadata]), tuple(got[Message]),
                        complete)


def read_records(path: str | Path) -> list[tuple[str, int, dict[str, Any]]]:
    """Return (topic, log time ns, record) of every message in a session.mcap, in log-time order.

    A file without its summary (the session was killed) is read up to its last whole chunk; InputError
    naming the file when it is empty or damaged.
    """
    contents = read_mcap(path)
    topics = {ch.id: ch.topic for ch in contents.channels}

    out: list[tuple[str, int, dict[str, Any]]] = []
    for m in contents.messages:
        try:
            out.append((topics[m.channel_id], m.log_time, json.loads(m.data)))
        except (KeyError, ValueError) as exc:
            raise InputError(f"{path}: message {m.sequence} on channel {m.channel_id} is not readable "
                             f"({type(exc).__name__}: {exc})") from None
    out.sort(key=lambda r: r[1])
    return out


def complete_file(path: str | Path) -> int | None:
    """Rewrite an MCAP without its summary into a complete one (every message kept); return its message count.

    None when the file already had its summary (left untouched). The new file replaces the old one
    atomically, so a failure leaves the original.
    """
    from mcap.writer import Writer

    path = Path(path)
    contents = read_mcap(path)
    if contents.complete:
        return None
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        writer = Writer(fh, chunk_size=CHUNK_BYTES, compression=_compression())
        writer.start(profile=PROFILE, library="kickflight (completed by hil report)")
        for meta in contents.metadata:
            writer.add_metadata(meta.name, dict(meta.metadata))
        schema_ids = {0: 0}
        for sc in contents.schemas:
            schema_ids[sc.id] = writer.register_schema(name=sc.name, encoding=sc.encoding, data=sc.data)
        channel_ids = {ch.id: writer.register_channel(topic=ch.topic, message_encoding=ch.message_encoding,
                                                      schema_id=schema_ids[ch.schema_id], metadata=dict(ch.metadata))
                       for ch in contents.channels}
        for m in contents.messages:
            writer.add_message(channel_id=channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                               publish_time=m.publish_time, sequence=m.sequence)
        writer.finish()
    os.replace(tmp, path)
    return len(contents.messages)
