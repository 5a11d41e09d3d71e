"""Binary poses (``mocap/<body>/pose/bin``, frames on ``mocap/frame/bin``): round trip, one-line refusals, a bridge.

The codec is ``firmware_model.wire.pose`` (72 bytes: version 1, padding, eight little-endian float64). The
bridge test runs real zenoh sessions on loopback and a real UDP socket standing in for the vehicle.
"""

import math
import os
import random
import socket
import struct
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.pose import (  # noqa: E402
    MalformedPose,
    PoseFormat,
    encode_frame_binary,
    encode_pose,
    encode_pose_binary,
    frame_name,
    parse_pose,
    parse_pose_binary,
    pose_key,
    split_frame,
)
from firmware_model.wire.zenoh_session import open_session  # noqa: E402
from mocap_bridge.bridge import Bridge, Route  # noqa: E402


def _quat(rng):
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q)) * rng.uniform(0.95, 1.05)
    return [v / n for v in q]


@pytest.mark.integration
def test_binary_poses_round_trip_to_the_same_sample_as_their_json():
    rng = random.Random(2)
    for _ in range(2000):
        t, pos, quat = rng.uniform(0, 1e5), [rng.uniform(-5, 5) for _ in range(3)], _quat(rng)
        got = parse_pose_binary(encode_pose_binary(t, pos, quat))
        assert got == parse_pose(encode_pose(t, pos, quat))  # same floats, same normalisation, bit for bit
        assert got.t == t and got.pos == tuple(pos)
    assert len(encode_pose_binary(1.0, (0, 0, 1), (1, 0, 0, 0))) == 72
    assert pose_key("cf1", PoseFormat.BINARY) == "mocap/cf1/pose/bin" and pose_key("cf1") == "mocap/cf1/pose"


def _bad_payloads():
    good = encode_pose_binary(1.0, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
    nums = struct.unpack("<8d", good[8:])
    out = {"empty": b"", "short": good[:71], "long": good + b"\0", "json": encode_pose(1.0, (0, 0, 1), (1, 0, 0, 0)),
           "version 0": b"\0" + good[1:], "version 2": b"\2" + good[1:],
           "zero quat": good[:8] + struct.pack("<8d", *nums[:4], 0.0, 0.0, 0.0, 0.0),
           "big quat": good[:8] + struct.pack("<8d", *nums[:4], 2.0, 0.0, 0.0, 0.0)}
    for i, name in enumerate(["t", "x", "y", "z", "qw", "qx", "qy", "qz"]):
        for bad in (math.nan, math.inf, -math.inf):
            vals = list(nums)
            vals[i] = bad
            out[f"{name}={bad}"] = good[:8] + struct.pack("<8d", *vals)
    return out


@pytest.mark.integration
@pytest.mark.parametrize("name, payload", list(_bad_payloads().items()))
def test_malformed_binary_poses_are_refused_with_one_line_naming_what_is_wrong(name, payload):
    with pytest.raises(MalformedPose) as err:
        parse_pose_binary(payload)
    text = str(err.value)
    assert text and "\n" not in text
    field = name.split("=")[0]
    expected = {"t": "'t'", "x": "'pos'", "y": "'pos'", "z": "'pos'"}.get(field, "'quat'" if field.startswith("q")
                                                                           or "quat" in field else "binary pose")
    assert expected in text


def _odometry_usecs(sock, seconds):
    parser = common.MAVLink(None)
    parser.robust_parsing = True
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        out += [m for m in parser.parse_buffer(data) or () if m.get_type() == "ODOMETRY"]
    return out


@pytest.mark.integration
def test_bridge_takes_binary_and_json_poses_and_counts_malformed_binary_without_errors(instance):
    body, zport, port = f"cf{1 + instance}", ports(instance).fabric_host, ports(instance).api_local
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", port))
    vehicle.settimeout(0.05)
    hub = open_session(listen=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    log = []
    bridge = Bridge(hub, [Route(body, f"udpout:127.0.0.1:{port}", sysid=1 + instance)], log=log.append).start()
    pub_session = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    try:
        binary = pub_session.declare_publisher(pose_key(body, PoseFormat.BINARY))
        text = pub_session.declare_publisher(pose_key(body))
        deadline = time.monotonic() + 5
        while bridge.stats()[body].received == 0 and time.monotonic() < deadline:
            binary.put(b"probe")  # malformed on purpose: the route is up once the bridge counts one
            time.sleep(0.02)
        bad = list(_bad_payloads().values())
        for k in range(120):  # binary and JSON interleaved, each followed by a malformed binary payload
            t, pos = 5.0 + k / 120.0, (0.01 * k, 0.0, 1.0)
            (binary.put(encode_pose_binary(t, pos, (1.0, 0.0, 0.0, 0.0))) if k % 2 else
             text.put(encode_pose(t, pos, (1.0, 0.0, 0.0, 0.0))))
            binary.put(bad[k % len(bad)])
            time.sleep(1 / 120)
        odo = _odometry_usecs(vehicle, 0.3)
        st = bridge.stats()[body]
    finally:
        bridge.stop()
        pub_session.close()
        hub.close()
        vehicle.close()
    usecs = {m.time_usec for m in odo if m.quality == 100}
    assert {int(round((5.0 + k / 120.0) * 1e6)) for k in range(3, 120)} <= usecs  # both formats reach the vehicle
    last = next(m for m in odo if m.time_usec == int(round((5.0 + 119 / 120.0) * 1e6)) and m.quality == 100)
    assert (last.x, last.y, last.z) == pytest.approx((0.0, 1.19, -1.0), abs=0.01)  # lab x east, z up -> NED
    assert st.errors == 0 and st.malformed >= 120 and st.tracks == 1
    assert 1 <= sum("malformed" in line for line in log) <= 3  # rate-limited one-liners


@pytest.mark.integration
def test_a_frame_of_binary_poses_splits_into_each_bodys_binary_pose():
    poses = [("cf1", 1.0, (0.1, 0.2, 1.0), (1.0, 0.0, 0.0, 0.0)), ("leg-left-ankle16", 1.0, (1.0, 2.0, 3.0),
                                                                   (0.0, 1.0, 0.0, 0.0))]
    payload = encode_frame_binary(poses)
    assert len(payload) == 8 + 2 * 88
    records = split_frame(payload)
    assert [n for n, _ in records] == [frame_name("cf1"), b"leg-left-ankle16"]
    for (_, pose), (_, t, pos, quat) in zip(records, poses, strict=True):
        assert pose == encode_pose_binary(t, pos, quat)
    assert split_frame(encode_frame_binary([])) == []
    with pytest.raises(ValueError, match="1..16"):
        frame_name("a-name-of-17-byte")


@pytest.mark.parametrize("payload, words", [
    (b"", "shorter than"), (b"\2\0\1\0", "shorter than"),
    (b"\1" + encode_frame_binary([("a", 0.0, (0, 0, 0), (1, 0, 0, 0))])[1:], "version 1"),
    (encode_frame_binary([("a", 0.0, (0, 0, 0), (1, 0, 0, 0))])[:-1], "for 1 bodies"),
    (encode_frame_binary([("a", 0.0, (0, 0, 0), (1, 0, 0, 0))]) + b"\0" * 88, "for 1 bodies"),
])
@pytest.mark.integration
def test_malformed_frames_are_refused_with_one_line(payload, words):
    with pytest.raises(MalformedPose, match=words) as err:
        split_frame(payload)
    assert "\n" not in str(err.value)


@pytest.mark.integration
def test_bridge_takes_its_bodies_from_frames_and_drops_only_what_is_malformed(instance):
    zport = ports(instance).fabric_host
    vehicles = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for v in vehicles:
        v.bind(("127.0.0.1", 0))
        v.settimeout(0.05)
    names = [f"f{instance}a", f"f{instance}b"]
    hub = open_session(listen=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    routes = [Route(n, f"udpout:127.0.0.1:{v.getsockname()[1]}", sysid=1 + k) for k, (n, v) in
              enumerate(zip(names, vehicles, strict=True))]
    bridge = Bridge(hub, routes, log=lambda line: None).start()
    pub_session = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    try:
        frames = pub_session.declare_publisher(pose_key("", PoseFormat.FRAME))
        deadline = time.monotonic() + 5
        while bridge.stats()[names[0]].received == 0 and time.monotonic() < deadline:
            frames.put(b"probe")  # a malformed frame: every body counts it
            time.sleep(0.02)
        before = bridge.stats()
        for k in range(100):
            t = 3.0 + k / 120.0
            z_b = math.nan if k == 50 else 2.0  # one bad record: only that body's sample is lost
            frames.put(encode_frame_binary([(names[0], t, (0.5, 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)),
                                            ("someone-else", t, (9.0, 9.0, 9.0), (1.0, 0.0, 0.0, 0.0)),
                                            (names[1], t, (0.0, 0.5, z_b), (1.0, 0.0, 0.0, 0.0))]))
            time.sleep(1 / 120)
        odo = [_odometry_usecs(v, 0.3) for v in vehicles]
        st = bridge.stats()
    finally:
        bridge.stop()
        pub_session.close()
        hub.close()
        for v in vehicles:
            v.close()
    for n, msgs, z in zip(names, odo, (-1.0, -2.0), strict=True):
        assert st[n].errors == 0 and st[n].received - before[n].received == 100
        fresh = [m for m in msgs if m.quality == 100]
        assert len(fresh) >= 95 and fresh[-1].z == pytest.approx(z, abs=1e-3)
    assert st[names[0]].malformed == before[names[0]].malformed
    assert st[names[1]].malformed == before[names[1]].malformed + 1
