"""A setpoint packed ahead of its deadline (``MavlinkClient.send_setpoint(at=...)``), over real UDP to a raw socket.

The session packs each frame where the spin starts, 2 ms before its deadline
(hil.session.scheduler.SPIN_S), with the link held, and only ``sendto`` follows the
spin; nothing else may take its sequence number or a later signing timestamp
meanwhile, and a stopped wait sends nothing.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import pytest

from firmware_model.wire.ports import ports
from hil.vehicle.client import MavlinkClient

pytestmark = pytest.mark.integration

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

KEY = bytes(range(32))


class RawVehicle:
    """A UDP socket that speaks first (a heartbeat, as PX4) and keeps what it receives, stamped on arrival."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = port
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        if key is not None:  # verifies what it parses, as a signing vehicle does
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = 0
        self.got: list[tuple[object, int]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        out = M.MAVLink(None, srcSystem=1, srcComponent=1)
        if self.mav.signing.secret_key is not None:
            out.signing.secret_key, out.signing.sign_outgoing = self.mav.signing.secret_key, True
            out.signing.timestamp = self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_hb:
                hb = out.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_STANDBY)
                self.sock.sendto(hb.pack(out), ("127.0.0.1", self.port))
                next_hb = time.monotonic() + 0.2
            try:
                data, _ = self.sock.recvfrom(2048)
            except socket.timeout:
                continue
            t_ns = time.monotonic_ns()
            for msg in self.mav.parse_buffer(data) or []:
                self.got.append((msg, t_ns))

    def of(self, name: str) -> list[tuple[object, int]]:
        return [(m, t) for m, t in self.got if m.get_type() == name]

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.sock.close()


@pytest.fixture
def link(instance, tmp_path):
    port = ports(instance).api_target
    vehicle = RawVehicle(port, KEY)
    client = MavlinkClient(f"udpin:127.0.0.1:{port}", tlog_path=str(tmp_path / "session.tlog"), signing_key=KEY)
    try:
        client.wait_heartbeat(10.0)
        yield client, vehicle
    finally:
        client.close()
        vehicle.close()


def _until(pred, timeout: float = 2.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_a_packed_frame_leaves_when_its_wait_returns_and_keeps_its_place_in_the_sequence(link):
    client, vehicle = link
    other = threading.Thread(target=lambda: client.send(client.conn.mav.param_request_list_encode(1, 1)))
    returned: list[int] = []

    def at():
        other.start()  # another thread sends while the frame waits for its deadline: it must wait too
        time.sleep(0.05)
        returned.append(time.monotonic_ns())
        return 123.0

    assert client.send_setpoint((0.1, 0.2, 1.0), time_boot_ms=4242, at=at) == 123.0
    other.join(2.0)
    assert _until(lambda: vehicle.of("SET_POSITION_TARGET_LOCAL_NED") and vehicle.of("PARAM_REQUEST_LIST"))
    (sp, t_sp), = vehicle.of("SET_POSITION_TARGET_LOCAL_NED")
    (req, t_req), = vehicle.of("PARAM_REQUEST_LIST")
    assert t_sp >= returned[0]  # not before its deadline
    assert sp.time_boot_ms == 4242 and sp.z == pytest.approx(-1.0) and sp.y == pytest.approx(0.1)
    # the other thread's message came after it, with a later sequence number (a GCS heartbeat may be between)
    assert t_req > t_sp and 1 <= (req.get_seq() - sp.get_seq()) % 256 <= 2
    # both signed, verified by the vehicle's parser (it drops a bad signature), timestamps in order
    assert sp.get_signed() and req.get_signed() and client.sent >= 2
    assert vehicle.mav.signing.badsig_count == 0


def test_a_stopped_wait_sends_nothing_and_takes_no_sequence_number(link, tmp_path):
    client, vehicle = link

    def counts() -> tuple[int, int]:
        # the GCS heartbeat thread sends (and takes a number) whenever its second is up: read the sequence
        # and the sent count together, under the link's send lock, and compare their advances
        with client._send_lock:
            return client.conn.mav.seq, client.sent

    seq0, sent0 = counts()
    assert client.send_setpoint((0.0, 0.0, 1.0), time_boot_ms=7, at=lambda: None) is None
    seq1, sent1 = counts()
    assert (seq1 - seq0) % 256 == sent1 - sent0  # every number taken went with a message sent (heartbeats only)
    assert client.send_setpoint((0.0, 0.0, 1.0), time_boot_ms=8, at=time.monotonic) is not None
    assert _until(lambda: vehicle.of("SET_POSITION_TARGET_LOCAL_NED"))
    time.sleep(0.1)
    assert [m.time_boot_ms for m, _ in vehicle.of("SET_POSITION_TARGET_LOCAL_NED")] == [8]
    client.close()  # flushes the tlog: the sent frame is recorded, the stopped one is not
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tmp_path / "session.tlog"))
    stamps = []
    while (m := log.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")) is not None:
        stamps.append(m.time_boot_ms)
    assert stamps == [8]
