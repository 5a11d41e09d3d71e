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


def test_an_isotropic_covariance_is_sent_as_the_rotated_products_give_it(instance):
    # a track's covariances are s I: the link writes s I in NED and in the body frame without the products;
    # pinned against the products themselves for tilted attitudes (a wrong layout or frame would differ by ~s)
    from pymavlink.dialects.v20 import common

    from firmware_model.wire.frames import quat_matrix, quat_zup_to_ned
    from mocap_bridge.vehicle_link import _cov_to_ned, _rt_c_r_upper, _urt21

    port = ports(instance).api_local
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", port))
    rx.settimeout(2.0)
    link = VehicleLink(f"udpout:127.0.0.1:{port}", sysid=7)
    parser = common.MAVLink(None)
    rng = random.Random(11)
    try:
        for k in range(40):
            q = [rng.gauss(0, 1) for _ in range(4)]
            norm = math.sqrt(sum(x * x for x in q))
            quat = tuple(x / norm for x in q)
            p, v = rng.uniform(1e-8, 1e-5), rng.uniform(1e-4, 1e-1)
            pc = ((p, 0.0, 0.0), (0.0, p, 0.0), (0.0, 0.0, p))
            vc = ((v, 0.0, 0.0), (0.0, v, 0.0), (0.0, 0.0, v))
            link.send(TrackEstimate(t=k / 360.0, pos=(0.1, 0.2, 1.0), vel=(0.3, -0.2, 0.1), quat=quat, pos_cov=pc,
                                    vel_cov=vc, status=TrackStatus.TRACKING, age_s=0.0, accepted=True,
                                    reset_counter=0, quality=100))
            m = parser.parse_buffer(rx.recv(4096))[0]
            r = quat_matrix(*quat_zup_to_ned(*quat))
            (c00, c01, c02), (_, c11, c12), (_, _, c22) = _cov_to_ned(pc)
            want_p = _urt21(c00, c01, c02, c11, c12, c22)
            want_v = _urt21(*_rt_c_r_upper(r, _cov_to_ned(vc)))
            for got, want, scale in ((m.pose_covariance, want_p, p), (m.velocity_covariance, want_v, v)):
                for g, w in zip(got, want, strict=True):
                    assert (math.isnan(g) and math.isnan(w)) or g == pytest.approx(w, rel=1e-6, abs=1e-6 * scale)
    finally:
        link.close()
        rx.close()
