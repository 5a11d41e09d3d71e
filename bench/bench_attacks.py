"""Signing attacks against the emulated vehicle: what gets through.

`python -m bench attacks` starts `hil emulate --signing-key` (instance 9) and counts answers to:
signed frames captured on the API port and replayed to the same port and to the GCS port, and
unsigned frames of an unknown message id from 10 senders (more than the link's 8 peers), after
which a signed client that is only a peer must still be served. Targets: 0, 0, 0 and served.
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import tempfile
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.ready import EMULATE_READY  # noqa: E402
from hil.fly.children import emulator_argv  # noqa: E402

M = mavlink2
INSTANCE = 9
KEY = bytes(range(32))


def _codec(key: bytes | None, link_id: int, sysid: int) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=190)
    if key is not None:
        mav.signing.secret_key, mav.signing.link_id, mav.signing.sign_outgoing = key, link_id, True
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


def _count(sock: socket.socket, mav, seconds: float, kind: str | None = "COMMAND_ACK") -> int:
    n, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(4096)
        except socket.timeout:
            continue
        if kind is None:  # any datagram at all
            n += 1
            continue
        n += sum(1 for m in (mav.parse_buffer(data) or []) if m.get_type() == kind)
    return n


def _request(mav, sysid: int) -> bytes:
    return bytes(mav.command_long_encode(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_HEARTBEAT,
                                         0, 0, 0, 0, 0, 0).pack(mav))


def main(argv: list[str]) -> None:
    """Print what each attack got from the vehicle."""
    p = ports(INSTANCE)
    sysid = 1 + INSTANCE
    with tempfile.NamedTemporaryFile("wb", suffix=".key", delete=False) as fh:
        fh.write(KEY)
    emu = subprocess.Popen(emulator_argv(instance=INSTANCE, signing_key=fh.name),
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
    try:
        assert emu.stdout.readline().startswith(EMULATE_READY)
        client, cmav = _sock(), _codec(KEY, 0, 245)
        captured = []
        for _ in range(20):
            frame = _request(cmav, sysid)
            client.sendto(frame, ("127.0.0.1", p.api_local))
            captured.append(frame)
            time.sleep(0.01)
        honest = _count(client, cmav, 1.0)
        attacker, amav = _sock(), _codec(KEY, 0, 246)  # same key only to read the vehicle's signed answers
        for frame in captured:
            attacker.sendto(frame, ("127.0.0.1", p.api_local))
        same_port = _count(attacker, amav, 1.0)
        for frame in captured:
            attacker.sendto(frame, ("127.0.0.1", p.gcs_local))
        other_port = _count(attacker, amav, 1.0)
        intruders = [_sock() for _ in range(10)]
        for s in intruders:
            for j in range(10):
                payload = b"\x01\x02\x03\x04"
                hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, j, 250, 1, 60123 & 0xFFFF, 60123 >> 16)
                s.sendto(hdr + payload + b"\x00\x00", ("127.0.0.1", p.api_local))
        time.sleep(0.3)
        peer, pmav = _sock(), _codec(KEY, 5, 247)
        peer.sendto(_request(pmav, sysid), ("127.0.0.1", p.api_local))
        served = _count(peer, pmav, 1.5)
        leaked = sum(_count(s, amav, 0.05, kind=None) for s in intruders)
    finally:
        emu.terminate()
        emu.wait(10)
        os.unlink(fh.name)
    print(f"{'honest signed requests answered':<52}{honest:>4} / 20")
    print(f"{'captured frames replayed to the same port, answered':<52}{same_port:>4} / 20   target 0")
    print(f"{'captured frames replayed to the GCS port, answered':<52}{other_port:>4} / 20   target 0")
    print(f"{'datagrams sent to 10 unsigned unknown-id senders':<52}{leaked:>4}        target 0")
    print(f"{'signed peer after them, requests answered':<52}{served:>4} / 1    target 1")
