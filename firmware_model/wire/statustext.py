"""The STATUSTEXT codec, both ways: long texts cut into chunks (the vehicle) and reassembled by id (the host).

A STATUSTEXT carries at most 50 bytes. PX4 sends a longer text as chunks
sharing a nonzero ``id`` with ``chunk_seq`` 0, 1, ...; the last chunk is the
one padded with NUL (shorter than 50 bytes). id 0 means a text complete in
one message. A text whose last chunk never arrives (a lost datagram) is still
reported, with the chunks that did arrive, so an error message can quote what
the vehicle said.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from firmware_model.wire.mavlink import MavMessage

CHUNK_LEN = 50  # bytes of text in one STATUSTEXT (MAVLink common.xml)
MAX_PENDING = 16  # texts being reassembled at once; a flood of ids cannot grow memory
MAX_CHUNKS = 32  # chunk_seq accepted per text (1600 bytes, far beyond any PX4 message)
MAX_KEPT = 1000  # whole texts remembered (a session says a few dozen)


def statustext_chunks(text: str, text_id: int) -> list[tuple[bytes, int, int]]:
    """Return the ``(text, id, chunk_seq)`` of the STATUSTEXT messages that carry ``text``.

    As PX4's STATUSTEXT stream and the MAVLink spec: a text that fits in one
    message goes alone with id 0; a longer one goes as chunks sharing the
    nonzero ``text_id``, chunk_seq 0, 1, ..., the receiver knowing the last
    by its NUL padding (a text of an exact multiple of CHUNK_LEN bytes
    gets an empty, all-NUL chunk so it is terminated too).
    """
    raw = text.encode("utf-8", "replace")
    if len(raw) <= CHUNK_LEN:
        return [(raw, 0, 0)]
    if not 0 < text_id < 0x10000:
        raise ValueError(f"STATUSTEXT id must be in 1..65535 for a chunked text, got {text_id}")
    chunks = [raw[i:i + CHUNK_LEN] for i in range(0, len(raw), CHUNK_LEN)]
    if len(chunks[-1]) == CHUNK_LEN:
        chunks.append(b"")
    return [(chunk, text_id, seq) for seq, chunk in enumerate(chunks)]



@dataclass
class _Pending:
    t: float  # monotonic s of the first chunk
    severity: int
    chunks: dict[int, bytes] = field(default_factory=dict)

    def text(self) -> str:
        """Return the chunks joined in sequence order, ``...`` where one is missing."""
        parts: list[bytes] = []
        for seq in range(max(self.chunks) + 1):
            parts.append(self.chunks.get(seq, b"..."))
        return b"".join(parts).decode("utf-8", "replace")


def _raw_text(msg: MavMessage) -> bytes:
    raw = getattr(msg, "_text_raw", None)  # pymavlink keeps the undecoded bytes (trailing NULs stripped)
    if isinstance(raw, (bytes, bytearray)):
        return bytes(raw).split(b"\x00", 1)[0]
    text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
    return text.split("\x00", 1)[0].encode("utf-8")


class StatusTexts:
    """Collects STATUSTEXT messages (from the receive thread) and returns whole texts (to any thread)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._done: list[tuple[float, int, str]] = []  # (monotonic of the first chunk, severity, text)
        self._pending: dict[int, _Pending] = {}  # id -> chunks so far

    def add(self, msg: MavMessage, now: float) -> None:
        """Take one STATUSTEXT message received at monotonic ``now``."""
        raw = _raw_text(msg)
        text_id = int(getattr(msg, "id", 0) or 0)  # a MAVLink 1 frame has no id: a single text
        seq = int(getattr(msg, "chunk_seq", 0) or 0)
        severity = int(msg.severity)
        with self._lock:
            if text_id == 0:
                self._keep(now, severity, raw.decode("utf-8", "replace"))
                return
            if not 0 <= seq < MAX_CHUNKS:
                return
            p = self._pending.get(text_id)
            if p is None or seq in p.chunks:  # a repeated seq: the id wrapped round, a new text starts
                if p is not None:
                    self._keep(p.t, p.severity, p.text())
                if len(self._pending) >= MAX_PENDING:
                    oldest = min(self._pending, key=lambda k: self._pending[k].t)
                    old = self._pending.pop(oldest)
                    self._keep(old.t, old.severity, old.text())
                p = self._pending[text_id] = _Pending(now, severity)
            p.chunks[seq] = raw
            if len(raw) < CHUNK_LEN:  # NUL-terminated: the last chunk
                del self._pending[text_id]
                self._keep(p.t, p.severity, p.text())

    def _keep(self, t: float, severity: int, text: str) -> None:
        self._done.append((t, severity, text))
        if len(self._done) > MAX_KEPT:
            del self._done[: len(self._done) - MAX_KEPT]

    def since(self, t_monotonic: float) -> list[str]:
        """Return the texts whose first chunk came at or after ``t_monotonic``, oldest first (unfinished ones too)."""
        with self._lock:
            rows = [row for row in self._done if row[0] >= t_monotonic]
            rows += [(p.t, p.severity, p.text()) for p in self._pending.values() if p.t >= t_monotonic]
        rows.sort(key=lambda row: row[0])
        return [text for (_t, _sev, text) in rows]
