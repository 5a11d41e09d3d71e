"""The bridge end to end in-process: real zenoh sessions on loopback -> Bridge -> real UDP MAVLink receiver.

Each test takes an instance from the ``instance`` fixture: its vehicle port (UDP 14580+N) is where a
plain receiver stands in for the vehicle, its zenoh fabric port is where the bridge listens.
"""

import json
import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.frames import (  # noqa: E402
    euler_zyx,  # noqa: E402
    quat_zup_to_ned,
    yaw_zup_to_ned,
    zup_to_ned,
)
from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.zenoh_session import open_session  # noqa: E402
from mocap_bridge.bridge import Bridge, Route  # noqa: E402

pytestmark = pytest.mark.integration


def yaw_quat(yaw):
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


class Rig:
    """A bridge listening on zenoh, a publisher peer connected to it, and a MAVLink UDP receiver."""

    def __init__(self, instance, zport, **bridge_kw):
        self.body = f"cf{1 + instance}"
        self.port = ports(instance).api_local
        self.rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}")
        self.bridge_session = open_session(listen=[f"tcp/127.0.0.1:{zport}"], scouting=False)
        self.zport = zport
        self.log = []
        self.bridge = Bridge(self.bridge_session, [Route(self.body, f"udpout:127.0.0.1:{self.port}", sysid=1 + instance)],
                             log=self.log.append, **bridge_kw).start()
        self.states = []
        self.pub_session = None
        self.open_publisher()

    def open_publisher(self):
        if self.pub_session is not None:
            self.pub_session.close()
        self.pub_session = open_session(connect=[f"tcp/127.0.0.1:{self.zport}"], scouting=False)
        self.pub = self.pub_session.declare_publisher(f"mocap/{self.body}/pose")
        self.state_sub = self.pub_session.declare_subscriber(
            f"kickflight/{self.body}/state", lambda s: self.states.append(json.loads(s.payload.to_bytes())))
        # wait until the route is up: a put that reaches the bridge
        deadline = time.monotonic() + 5
        before = self.bridge.stats()[self.body].received
        while self.bridge.stats()[self.body].received == before and time.monotonic() < deadline:
            self.pub.put(b"probe")  # malformed on purpose: counted, never filtered
            time.sleep(0.02)

    def put(self, t, pos, quat=(1.0, 0.0, 0.0, 0.0)):
        self.pub.put(json.dumps({"t": t, "pos": list(pos), "quat": list(quat)}).encode())

    def stream(self, t0, n, pos_of_t, quat=(1.0, 0.0, 0.0, 0.0), rate=120.0, speed=1.0):
        for k in range(n):
            t = t0 + k / rate
            self.put(t, pos_of_t(t), quat)
            time.sleep(1.0 / (rate * speed))
        return t0 + n / rate

    def drain(self, seconds=0.3, kind=None):
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            m = self.rx.recv_match(blocking=True, timeout=0.05)
            if m is not None and (kind is None or m.get_type() == kind):
                out.append(m)
        return out

    def close(self):
        self.bridge.stop()
        self.pub_session.close()
        self.bridge_session.close()
        self.rx.close()


@pytest.fixture
def rig(request, instance):
    r = Rig(instance, ports(instance).fabric_host, **request.param)
    yield r
    r.close()


@pytest.mark.parametrize("rig", [{"dispatch": "callback"}, {"dispatch": "thread"}],
                         indirect=True, ids=["callback", "thread"])
def test_poses_from_a_plain_zenoh_session_reach_the_vehicle_as_odometry_in_ned(rig):
    v = 0.5  # m/s along lab x, the body's forward axis at yaw 0
    rig.stream(0.0, 60, lambda t: (0.3 + v * t, 0.2, 1.1))
    msgs = rig.drain(0.15)
    odo = [m for m in msgs if m.get_type() == "ODOMETRY" and m.quality == 100]  # not the coasting tail
    hb = [m for m in msgs + rig.drain(1.1, "HEARTBEAT") if m.get_type() == "HEARTBEAT"]
    assert len(odo) >= 50
    last = odo[-1]
    t = last.time_usec / 1e6
    n, e, d = zup_to_ned(0.3 + v * t, 0.2, 1.1)
    assert (last.x, last.y, last.z) == pytest.approx((n, e, d), abs=0.003)
    assert (last.x, last.y, last.z) == pytest.approx((0.2, 0.3 + v * t, -1.1), abs=0.003)  # NED = (y, x, -z)
    assert last.frame_id == mavutil.mavlink.MAV_FRAME_LOCAL_NED
    assert last.child_frame_id == mavutil.mavlink.MAV_FRAME_BODY_FRD
    assert last.estimator_type == mavutil.mavlink.MAV_ESTIMATOR_TYPE_VISION
    assert tuple(last.q) == pytest.approx(quat_zup_to_ned(1.0, 0.0, 0.0, 0.0), abs=1e-6)
    # velocity in body FRD: forward 0.5 m/s, nothing sideways or vertical
    assert (last.vx, last.vy, last.vz) == pytest.approx((v, 0.0, 0.0), abs=0.1)
    cov = last.pose_covariance
    assert 0.0 < cov[0] < 1e-5 and 0.0 < cov[6] < 1e-5 and 0.0 < cov[11] < 1e-5  # x, y, z variances
    assert all(math.isnan(c) for c in cov[15:]) and math.isnan(cov[3])  # attitude unknown: NaN
    assert last.quality == 100 and last.reset_counter == 0
    src = last.get_srcSystem(), last.get_srcComponent()
    assert src == (int(rig.body[2:]), 197)
    assert hb and hb[0].type == mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER and hb[0].get_srcComponent() == 197
    tracked = [s for s in rig.states if s["status"] == "tracking"]
    assert tracked and tracked[-1]["pos"] == pytest.approx([0.3 + v * tracked[-1]["t"], 0.2, 1.1], abs=0.003)


@pytest.mark.parametrize("rig", [{"message": "vision"}], indirect=True)
def test_vision_position_estimate_carries_ned_position_and_yaw(rig):
    yaw = 0.6
    rig.stream(0.0, 30, lambda t: (1.0, -0.5, 0.8), quat=yaw_quat(yaw))
    vis = rig.drain(0.15, "VISION_POSITION_ESTIMATE")
    assert len(vis) >= 25
    last = vis[-1]
    assert (last.x, last.y, last.z) == pytest.approx((-0.5, 1.0, -0.8), abs=0.002)
    assert last.yaw == pytest.approx(yaw_zup_to_ned(yaw), abs=1e-5)
    assert (last.roll, last.pitch, last.yaw) == pytest.approx(euler_zyx(*quat_zup_to_ned(*yaw_quat(yaw))), abs=1e-6)


@pytest.mark.parametrize("rig", [{}], indirect=True)
def test_malformed_payloads_are_counted_and_dropped_without_stopping_the_stream(rig):
    bad = [b"", b"not json", b"[1,2,3]", b'{"t": 1}', b'{"t": 0.1, "pos": [1, 2], "quat": [1, 0, 0, 0]}',
           b'{"t": NaN, "pos": [0, 0, 1], "quat": [1, 0, 0, 0]}', b'{"t": 0.2, "pos": [0, 0, "x"], "quat": [1, 0, 0, 0]}',
           b'{"t": 0.3, "pos": [0, 0, 1], "quat": [0, 0, 0, 0]}', b"\xff\xfe", b'{"t": 0.4, "pos": [1e400, 0, 1], "quat": [1,0,0,0]}']
    before = rig.bridge.stats()[rig.body].malformed
    for k in range(60):
        rig.put(k / 120.0, (0.0, 0.0, 1.0))
        rig.pub.put(bad[k % len(bad)])
        time.sleep(1 / 120)
    odo = rig.drain(0.15, "ODOMETRY")
    st = rig.bridge.stats()[rig.body]
    assert st.malformed - before == 60 and st.errors == 0
    assert len(odo) >= 55 and odo[-1].z == pytest.approx(-1.0, abs=0.002)
    warnings = [line for line in rig.log if "malformed" in line]
    assert 1 <= len(warnings) <= 2  # rate-limited: not one line per bad payload


@pytest.mark.parametrize("rig", [{}], indirect=True)
def test_publisher_restart_is_reacquired_as_a_new_track(rig):
    rig.stream(10.0, 40, lambda t: (0.0, 0.0, 1.0))
    assert rig.drain(0.1, "ODOMETRY")[-1].reset_counter == 0
    rig.open_publisher()  # a new session: the emulator restarted, its clock from zero, somewhere else
    rig.stream(0.0, 40, lambda t: (0.5, 0.5, 1.5))
    odo = rig.drain(0.15, "ODOMETRY")
    assert odo[-1].reset_counter == 1
    assert (odo[-1].x, odo[-1].y, odo[-1].z) == pytest.approx((0.5, 0.5, -1.5), abs=0.002)
    assert rig.bridge.stats()[rig.body].tracks == 2


@pytest.mark.parametrize("rig", [{}], indirect=True)
def test_dropout_coasts_then_goes_lost_then_reacquires(rig):
    t = rig.stream(0.0, 40, lambda t: (0.1, 0.2, 1.0))
    rig.drain(0.02)
    lost_at = time.monotonic()
    during = rig.drain(0.5, "ODOMETRY")  # nothing published for 0.5 s
    coasted = [m for m in during if m.quality < 100]
    assert coasted, "no coasting estimates during the dropout"
    assert all(m.quality > 0 for m in during)
    assert during[-1].time_usec / 1e6 <= t + 0.2 + 0.02  # sending stopped once lost (mocap_timeout_s 0.2)
    statuses = [s["status"] for s in rig.states]
    assert "coasting" in statuses and statuses[-1] == "lost"
    assert time.monotonic() - lost_at >= 0.4
    rig.stream(t + 0.5, 20, lambda t: (0.1, 0.2, 1.0))
    odo = rig.drain(0.1, "ODOMETRY")
    fresh = [m for m in odo if m.quality == 100]
    assert fresh and all(m.reset_counter == 1 for m in fresh)
    assert "tracking" in [s["status"] for s in rig.states[-25:]]
    st = rig.bridge.stats()[rig.body]
    assert st.lost == 1 and st.tracks == 2


@pytest.mark.parametrize("rig", [{}], indirect=True)
def test_a_single_30cm_jump_never_reaches_the_vehicle(rig):
    def path(t):
        return (0.8, 0.0, 1.0) if abs(t - 0.25) < 1e-6 else (0.5, 0.0, 1.0)
    rig.stream(0.0, 60, path)
    odo = rig.drain(0.15, "ODOMETRY")
    assert max(m.y for m in odo) < 0.505  # lab x is NED y
    assert rig.bridge.stats()[rig.body].rejected == 1


def test_bridge_publishes_the_filtered_state_for_the_recorder_with_cov_age_status(instance):
    r = Rig(instance, ports(instance).fabric_host)
    try:
        r.stream(0.0, 10, lambda t: (0.0, 0.0, 1.0))
        time.sleep(0.05)
        docs = list(r.states)
    finally:
        r.close()
    assert docs, "no state published"
    doc = [d for d in docs if d["status"] == "tracking"][-1]
    assert {"t", "pos", "vel", "pos_cov", "vel_cov", "age", "status", "quality", "reset_counter", "body"} <= set(doc)
    assert len(doc["pos_cov"]) == 3 and doc["age"] == 0.0 and doc["body"] == f"cf{1 + instance}"
    assert doc["status"] == "tracking" and doc["pos"] == pytest.approx([0.0, 0.0, 1.0], abs=1e-3)


def test_covariance_and_body_velocity_are_converted_axis_by_axis(instance):
    # an anisotropic covariance and a yawed body pin the permutation and the body rotation
    from mocap_bridge.track import TrackEstimate, TrackStatus
    from mocap_bridge.vehicle_link import VehicleLink

    port = ports(instance).api_local
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    link = VehicleLink(f"udpout:127.0.0.1:{port}", sysid=1 + instance)
    try:
        yaw = math.pi / 2  # lab +y is the body's forward: a body moving along lab +y moves forward
        cov = ((1e-6, 0.0, 0.0), (0.0, 2e-6, 0.0), (0.0, 0.0, 3e-6))
        vcov = ((4e-4, 0.0, 0.0), (0.0, 5e-4, 0.0), (0.0, 0.0, 6e-4))
        est = TrackEstimate(t=2.5, pos=(0.1, 0.2, 1.0), vel=(0.0, 0.7, 0.1), quat=yaw_quat(yaw), pos_cov=cov,
                            vel_cov=vcov, status=TrackStatus.TRACKING, age_s=0.0, accepted=True, reset_counter=3,
                            quality=100)
        link.send(est)
        m = rx.recv_match(type="ODOMETRY", blocking=True, timeout=2.0)
    finally:
        link.close()
        rx.close()
    assert m is not None and m.time_usec == 2_500_000 and m.reset_counter == 3
    c = m.pose_covariance
    assert (c[0], c[6], c[11]) == pytest.approx((2e-6, 1e-6, 3e-6))  # north = lab y, east = lab x, down = lab z
    # body FRD: forward 0.7 m/s, right 0, down -0.1 (climbing)
    assert (m.vx, m.vy, m.vz) == pytest.approx((0.7, 0.0, -0.1), abs=1e-6)
    vc = m.velocity_covariance
    assert (vc[0], vc[6], vc[11]) == pytest.approx((5e-4, 4e-4, 6e-4), rel=1e-5)  # forward = lab y, right = lab -x


@pytest.mark.parametrize("rig", [{"speed": 5.0}], indirect=True)
def test_a_sped_up_emulator_loses_the_track_after_the_same_simulated_gap(rig):
    # at --speed 5 the samples' clock runs 5x the wall clock: 0.1 s of wall silence is 0.5 s of sample time
    t = rig.stream(0.0, 40, lambda t: (0.0, 0.0, 1.0), speed=5.0)  # 120 Hz of sample time, 600 Hz of wall time
    time.sleep(0.1)
    assert rig.states[-1]["status"] == "lost"
    assert rig.states[-1]["age"] == pytest.approx(0.2, abs=0.06)  # lost at lost_after_s of sample time
    assert rig.states[-1]["t"] < t + 0.3


def test_the_state_is_published_only_while_a_subscriber_wants_it(instance):
    # formatting the state costs ~10 us a sample: none for no subscriber, every estimate again once one is back
    r = Rig(instance, ports(instance).fabric_host)
    try:
        r.state_sub.undeclare()
        deadline = time.monotonic() + 5
        while r.bridge._bodies[r.body].state_wanted and time.monotonic() < deadline:
            time.sleep(0.01)
        t = r.stream(0.0, 20, lambda t: (0.0, 0.0, 1.0))
        unwatched = r.bridge.stats()[r.body]
        r.state_sub = r.pub_session.declare_subscriber(
            f"kickflight/{r.body}/state", lambda s: r.states.append(json.loads(s.payload.to_bytes())))
        while not r.bridge._bodies[r.body].state_wanted and time.monotonic() < deadline:
            time.sleep(0.01)
        n_before = len(r.states)
        r.stream(t, 20, lambda t: (0.0, 0.0, 1.0))
        time.sleep(0.1)
        watched = r.bridge.stats()[r.body]
    finally:
        r.close()
    assert unwatched.received >= 20 and unwatched.sent >= 15 and unwatched.published == 0
    assert watched.published - unwatched.published >= 20  # each sample's estimate (and any coasted one)
    fresh = r.states[n_before:]
    assert len(fresh) >= 20 and sum(d["status"] == "tracking" for d in fresh) >= 15
