"""The bridge's direct MAVLink packing sends exactly the bytes pymavlink's generic path would.

Two real VehicleLinks over UDP on loopback, one on the direct packer, one forced onto pymavlink's
``*_send``; every datagram (heartbeats interleaved, so the shared sequence number is checked too) must be
byte-identical, over estimates with NaN covariances, zero fields (trailing-zero trimming), negative
values and a wrapping sequence number.
"""

import math
import os
import random
import socket

import pytest

os.environ.setdefault("MAVLINK20", "1")

from firmware_model.wire.ports import ports  # noqa: E402
from mocap_bridge.track import TrackEstimate, TrackStatus  # noqa: E402
from mocap_bridge.vehicle_link import VehicleLink, _x25  # noqa: E402

pytestmark = pytest.mark.integration


def _estimates(n):
    rng = random.Random(7)
    for k in range(n):
        a = rng.uniform(-math.pi, math.pi)
        quat = (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)) if k % 3 else (1.0, 0.0, 0.0, 0.0)
        pos = (0.0, 0.0, 0.0) if k % 7 == 0 else tuple(rng.uniform(-3, 3) for _ in range(3))
        vel = (0.0, 0.0, 0.0) if k % 5 == 0 else tuple(rng.uniform(-2, 2) for _ in range(3))
        c = rng.uniform(1e-7, 1e-4)
        cov = ((c, c / 10, -c / 20), (c / 10, 2 * c, 0.0), (-c / 20, 0.0, 3 * c))
        yield TrackEstimate(t=k / 360.0, pos=pos, vel=vel, quat=quat, pos_cov=cov, vel_cov=cov,
                            status=TrackStatus.TRACKING, age_s=0.0, accepted=True,
                            reset_counter=k // 100, quality=0 if k % 11 == 0 else 100)


def _datagrams(url_port, message, fast, n):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", url_port))
    rx.settimeout(2.0)
    link = VehicleLink(f"udpout:127.0.0.1:{url_port}", sysid=7, message=message)
    link._fast = fast  # the pymavlink path is what a signed link uses
    out = []
    try:
        for k, est in enumerate(_estimates(n)):
            link.send(est)
            out.append(rx.recv(4096))
            if k % 50 == 0:
                link.heartbeat()
                out.append(rx.recv(4096))
    finally:
        link.close()
        rx.close()
    return out


@pytest.mark.parametrize("message", ["odometry", "vision"])
def test_direct_packing_is_byte_identical_to_pymavlink(instance, message):
    port = ports(instance).api_local
    n = 300  # > 256 datagrams: the sequence number wraps
    fast = _datagrams(port, message, True, n)
    slow = _datagrams(port, message, False, n)
    assert len(fast) == len(slow) == n + 6
    for k, (a, b) in enumerate(zip(fast, slow)):
        assert a == b, f"datagram {k} differs"


def test_x25_matches_pymavlinks_reference_crc():
    from pymavlink.generator.mavcrc import x25crc_slow

    rng = random.Random(3)
    for n in (0, 1, 2, 33, 230):
        buf = bytes(rng.randrange(256) for _ in range(n))
        assert _x25(buf) == x25crc_slow(buf).crc
