"""MAVLink 2 signing: with --signing-key the vehicle signs what it sends and takes only correctly signed, fresh messages."""

from __future__ import annotations

import os

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink: a v1 mavutil would rebuild its codec (and drop signing) on the first v2 frame
from emulate_harness import command, start_emulator, wait_ack, wait_for
from pymavlink import mavutil  # noqa: E402

pytestmark = pytest.mark.integration

M = mavutil.mavlink
KEY = bytes(range(32))


def _conn(emu, key: bytes | None):
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{emu.api_port}", source_system=245, source_component=190)
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    c.target_system, c.target_component = emu.sysid, 1
    c.recv_match(blocking=True, timeout=3)  # udpin learns where the vehicle is from its first datagram
    assert c.clients
    return c


def test_signed_vehicle_takes_only_signed_fresh_commands_and_signs_its_own(tmp_path, instance):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    emu = start_emulator(instance, "--signing-key", str(key_file), speed=2.0)
    try:
        signed = _conn(emu, KEY)
        hb = wait_for(signed, lambda m: True, "HEARTBEAT", 5.0)
        assert hb is not None and hb._signed  # verified against our key by pymavlink
        assert command(signed, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        # a recorded signed frame sent again is a replay: dropped, no answer
        frame = signed.mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                               M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0).pack(signed.mav)
        signed.write(frame)
        assert wait_ack(signed, M.MAV_CMD_REQUEST_MESSAGE, 2.0) == M.MAV_RESULT_ACCEPTED
        signed.write(frame)
        assert wait_ack(signed, M.MAV_CMD_REQUEST_MESSAGE, 0.7) is None
        signed.close()

        unsigned = _conn(emu, None)
        assert command(unsigned, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.8) is None
        unsigned.close()
        wrong = _conn(emu, os.urandom(32))
        assert command(wrong, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.8) is None
        wrong.close()
    finally:
        assert emu.stop() == 0
    # the refusals were signature refusals (unsigned, forged, replayed), counted on the stop line
    badsig = int(emu.stderr.split("api in ")[1].split("badsig ")[1].split(";")[0].split()[0])
    assert badsig >= 3


# -- issue 14: the attacks that got through before -------------------------------------------------

import socket  # noqa: E402
import struct  # noqa: E402
import time  # noqa: E402

import pytest  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402


def _raw(key: bytes | None, link_id: int, source_system: int = 245):
    """Return (socket, codec): a bare UDP socket and a MAVLink 2 codec signing with ``link_id``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.1)
    mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=190)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.link_id = link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return sock, mav


def _received(sock, mav, seconds: float, kind: str | None = None) -> list:
    """Return the messages (of ``kind``) that reach ``sock`` within ``seconds``."""
    got = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            data = sock.recv(2048)
        except (socket.timeout, BlockingIOError):
            continue
        for m in mav.parse_buffer(data) or []:
            if kind is None or m.get_type() == kind:
                got.append(m)
    return got


def test_a_signed_frame_replayed_to_the_other_port_is_refused(tmp_path, instance):
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(KEY)
    emu = start_emulator(instance, "--signing-key", str(key_file), speed=2.0)
    gcs_port = 18570 + instance
    try:
        signed = _conn(emu, KEY)
        frame = signed.mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                               M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(signed.mav)
        signed.write(frame)  # captured on the API port, accepted there
        assert wait_ack(signed, M.MAV_CMD_REQUEST_MESSAGE, 2.0) == M.MAV_RESULT_ACCEPTED
        sock, mav = _raw(KEY, link_id=3, source_system=246)
        fresh = mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                        M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(mav)
        sock.sendto(fresh, ("127.0.0.1", gcs_port))  # the GCS port answers a fresh signed command ...
        assert _received(sock, mav, 2.0, "COMMAND_ACK")
        sock.sendto(bytes(frame), ("127.0.0.1", gcs_port))  # ... but not the API port's frame replayed to it
        assert _received(sock, mav, 1.0, "COMMAND_ACK") == []
        sock.close()
        signed.close()
    finally:
        assert emu.stop() == 0


def _unsigned_unknown_id(seq: int, msg_id: int = 60123) -> bytes:
    payload = b"\x01\x02\x03\x04"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, 250, 1, msg_id & 0xFFFF, msg_id >> 16)
    return header + payload + b"\x00\x00"  # pymavlink never checks the CRC of an unknown id


def test_unsigned_frames_of_unknown_ids_make_no_peer_and_lock_nobody_out(tmp_path, instance):
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(KEY)
    emu = start_emulator(instance, "--signing-key", str(key_file), speed=2.0)
    try:
        intruders = [_raw(None, 0) for _ in range(10)]  # more than the link's 8 peers
        for k, (sock, _) in enumerate(intruders):
            for j in range(3):
                sock.sendto(_unsigned_unknown_id(3 * k + j), ("127.0.0.1", emu.vehicle_port))
        time.sleep(0.3)
        # a signed client on the same port, known only as a peer (not the link's target), is still served
        client, mav = _raw(KEY, link_id=5, source_system=247)
        hb = mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
        client.sendto(hb, ("127.0.0.1", emu.vehicle_port))
        req = mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                      M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0).pack(mav)
        client.sendto(req, ("127.0.0.1", emu.vehicle_port))
        assert _received(client, mav, 2.0, "COMMAND_ACK")
        assert _received(client, mav, 1.5, "HEARTBEAT")  # and gets the telemetry a peer gets
        for sock, codec in intruders:
            assert _received(sock, codec, 0.1) == []  # the intruders get nothing
            sock.close()
        client.close()
    finally:
        assert emu.stop() == 0
    badsig = int(emu.stderr.split("api in ")[1].split("badsig ")[1].split(";")[0].split()[0])
    assert badsig >= 30  # each unsigned frame counted as a signature refusal


def test_the_vehicle_names_signing_when_it_drops_a_senders_messages(tmp_path, instance):
    # issue 14: an unsigned bridge was ignored in silence and fly blamed mocap; now the vehicle says why
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(KEY)
    emu = start_emulator(instance, "--signing-key", str(key_file), speed=2.0)
    try:
        signed = _conn(emu, KEY)
        sock, mav = _raw(None, 0)
        hb = mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)
        sock.sendto(hb, ("127.0.0.1", emu.vehicle_port))
        port = sock.getsockname()[1]
        text = wait_for(signed, lambda m: m.text.startswith("Signing: dropped frames"), "STATUSTEXT", 3.0)
        assert text is not None and text.text.endswith(f"from 127.0.0.1:{port}")
        sock.close()
        signed.close()
    finally:
        assert emu.stop() == 0
