"""Long STATUSTEXT: the emulated vehicle sends it in chunks as PX4 does, the host reassembles it by id."""

from __future__ import annotations

import os
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink: a v1 mavutil would rebuild its codec on the first v2 frame
from emulate_harness import start_emulator
from pymavlink.dialects.v20 import common as M  # noqa: E402

from firmware_model.wire.statustext import CHUNK_LEN as STATUSTEXT_LEN
from firmware_model.wire.statustext import StatusTexts, statustext_chunks
from hil.vehicle.client import MavlinkClient
from hil.vehicle.interface import FlightMode

OFFBOARD_REFUSAL = "Switching to OFFBOARD denied: no offboard setpoint stream"  # 57 bytes: two chunks


def _wire(text: bytes, text_id: int, seq: int, severity: int = 4):
    """Return a STATUSTEXT as a receiver decodes it from the wire."""
    buf = M.MAVLink_statustext_message(severity, text, text_id, seq).pack(M.MAVLink(None, 1, 1))
    return M.MAVLink(None).decode(bytearray(buf))


@pytest.mark.unit
def test_chunks_follow_the_mavlink_spec():
    assert statustext_chunks("Armed", 9) == [(b"Armed", 0, 0)]  # fits: alone, id 0
    assert statustext_chunks("x" * STATUSTEXT_LEN, 9) == [(b"x" * 50, 0, 0)]
    chunks = statustext_chunks(OFFBOARD_REFUSAL, 9)
    assert [(i, s) for (_c, i, s) in chunks] == [(9, 0), (9, 1)]
    assert b"".join(c for (c, _i, _s) in chunks).decode() == OFFBOARD_REFUSAL
    assert len(chunks[0][0]) == 50 and len(chunks[-1][0]) < 50  # the last one is NUL-padded
    exact = statustext_chunks("y" * 100, 3)  # a multiple of 50: an empty chunk terminates it
    assert [c for (c, _i, _s) in exact] == [b"y" * 50, b"y" * 50, b""]


@pytest.mark.unit
def test_reassembly_by_id_interleaved_and_with_a_lost_last_chunk():
    texts = StatusTexts()
    t0 = time.monotonic()
    a = statustext_chunks("A" * 60 + " end of a", 1)
    b = statustext_chunks("B" * 55, 2)
    for msg in (_wire(*a[0]), _wire(*b[0]), _wire(b"Armed", 0, 0), _wire(*b[1]), _wire(*a[1])):
        texts.add(msg, time.monotonic())
    assert texts.since(t0) == ["A" * 60 + " end of a", "B" * 55, "Armed"]  # ordered by their first chunk
    t1 = time.monotonic()
    texts.add(_wire(b"C" * 50, 3, 0), t1)  # its last chunk is lost: what came is still quoted
    assert texts.since(t1) == ["C" * 50]
    texts.add(_wire(b"D" * 50, 3, 0), time.monotonic())  # id 3 reused: the old text is closed, a new one starts
    texts.add(_wire(b"d", 3, 1), time.monotonic())
    assert texts.since(t1) == ["C" * 50, "D" * 50 + "d"]


@pytest.mark.integration
def test_refused_offboard_reason_reaches_the_host_whole_over_udp(instance):
    emu = start_emulator(instance, speed=2.0)
    client = None
    try:
        client = MavlinkClient(f"udpin:127.0.0.1:{emu.api_port}")
        client.wait_heartbeat(10.0)
        since = time.monotonic()
        assert client.set_mode(FlightMode.OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
        # the vehicle says why before it ACKs: whole, and already there when the refusal is known
        assert client.statustexts_since(since)[-1] == OFFBOARD_REFUSAL
        assert client.reason_since(since, wait_s=0.0) == OFFBOARD_REFUSAL
        quiet = time.monotonic()
        assert client.reason_since(quiet, wait_s=0.1) is None  # nothing said since: waits, then None
        assert time.monotonic() - quiet >= 0.1
    finally:
        if client is not None:
            client.close()
        assert emu.stop() == 0, emu.stderr
