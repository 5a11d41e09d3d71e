"""The host's MAVLink link keeps what a vehicle sent while its receive thread was not scheduled."""

import socket

import pytest

from hil.vehicle.client import open_quietly

pytestmark = pytest.mark.integration  # a real UDP socket


def test_a_udp_link_holds_seconds_of_a_vehicles_stream_unread(instance):
    # 163 datagrams/s (an emulator's MAVLink stream at 1x); 3 s unread must all be there when the thread runs
    port = 14900 + instance
    conn = open_quietly(f"udpin:127.0.0.1:{port}", f"udpin:127.0.0.1:{port}", 57600)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frame = bytes(60)  # the size of a HEARTBEAT/ATTITUDE frame
        n = 3 * 163
        for _ in range(n):
            tx.sendto(frame, ("127.0.0.1", port))
        conn.port.setblocking(False)
        got = 0
        try:
            while conn.port.recv(2048):
                got += 1
        except BlockingIOError:
            pass
        assert got == n  # the default 212 KB buffer keeps about 256 of them
    finally:
        tx.close()
        conn.close()
