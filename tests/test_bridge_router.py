"""Across machines (issue 25, item 4): mocap PC and flight PC in two network namespaces, joined by a zenoh router.

The test makes its own namespaces and a veth pair between them (10.254.0.1/30 and .2, a private /30
that exists only inside the two namespaces, removed afterwards even on failure), so the traffic never
leaves this machine. Mocap PC (10.254.0.1): the mock mocap publisher (`hil bridge --publish-only`,
certificate kickflight-mocap) and the bridge (`hil bridge --via-router`, kickflight-bridge). Flight PC
(10.254.0.2): the router (`hil bridge --as-router`, zenoh's router mode, kickflight-router, enforcing the
access control of tests/test_zenoh_security.py) and the host (kickflight-host: subscribes to the state,
receives the MAVLink, and tries to put poses on mocap/cf1/pose, which the router must refuse).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile

import pytest
from zenoh_pki import make_pki

from firmware_model.wire.zenoh_session import (
    BRIDGE_CN,
    MOCAP_PUBLISHER_CN,
    ROUTER_CN,
    secure_config_text,
    secure_router_client_text,
)
from hil.fly.children import BridgeProcess, bridge_argv

pytestmark = pytest.mark.integration

HOST_CN = "kickflight-host"
MOCAP_PC, FLIGHT_PC = "10.254.0.1", "10.254.0.2"
ROUTER = f"tls/{FLIGHT_PC}:7447"
VEHICLE_PORT = 14581
MOCK_POSE = (1.0, 2.0, 3.0)

_HOST_CHILD = r"""
import json, os, socket, sys, threading, time
os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common
from firmware_model.wire.pose import encode_pose
from firmware_model.wire.zenoh_session import open_session
config, addr, port, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
session = open_session(config)
states, odometry = [], []
session.declare_subscriber("kickflight/cf1/state", lambda s: states.append(json.loads(s.payload.to_bytes())))
vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
vehicle.bind((addr, port))
vehicle.settimeout(0.1)
parser = common.MAVLink(None)
parser.robust_parsing = True
done = threading.Event()
def receive():
    while not done.is_set():
        try:
            data = vehicle.recv(4096)
        except TimeoutError:
            continue
        odometry.extend((m.x, m.y, m.z) for m in parser.parse_buffer(data) or () if m.get_type() == "ODOMETRY")
threading.Thread(target=receive, daemon=True).start()
attack = session.declare_publisher("mocap/cf1/pose")  # this certificate has no right to put mocap/**
t0 = time.time()
while time.time() - t0 < seconds:
    now = time.time()
    attack.put(encode_pose(now, (1.0 + 0.5 * (now - t0), 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)))  # walking away, 0.5 m/s
    time.sleep(0.01)
done.set()
session.close()
print(json.dumps({"states": states, "odometry": odometry}))
"""


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


def _netns_usable() -> bool:
    if os.geteuid() != 0 or shutil.which("ip") is None:
        return False
    probe = f"kfprobe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired, OSError):
        return False
    _ip("netns", "del", probe)
    return True


@pytest.fixture
def two_machines():
    """Yield (mocap PC namespace, flight PC namespace) joined by a veth pair; remove both afterwards."""
    if not _netns_usable():
        pytest.skip("needs root and `ip netns` (network namespaces)")
    tag = os.getpid() % 100000
    mocap_ns, flight_ns = f"kf-mocap-{tag}", f"kf-flight-{tag}"
    made = []
    try:
        for ns in (mocap_ns, flight_ns):
            _ip("netns", "add", ns)
            made.append(ns)
        _ip("link", "add", f"kfm{tag}", "netns", mocap_ns, "type", "veth", "peer", "name", f"kff{tag}",
            "netns", flight_ns)
        for ns, dev, addr in ((mocap_ns, f"kfm{tag}", MOCAP_PC), (flight_ns, f"kff{tag}", FLIGHT_PC)):
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield mocap_ns, flight_ns
    finally:
        for ns in made:  # deleting a namespace deletes its end of the veth pair, and so the pair
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _in_namespace(ns: str, log_dir: str, name: str, **options) -> BridgeProcess:
    proc = BridgeProcess(["ip", "netns", "exec", ns, *bridge_argv(**options)], tempfile.TemporaryDirectory(dir=log_dir))
    try:
        proc.wait_ready(30.0)
    except Exception:
        proc.stop()
        pytest.fail(f"{name} not ready: {proc.stderr_text[-600:]}")
    return proc


def test_state_and_mavlink_cross_two_namespaces_through_a_tls_router_that_refuses_foreign_poses(two_machines,
                                                                                                   tmp_path):
    mocap_ns, flight_ns = two_machines
    pki = make_pki(tmp_path / "pki", [MOCAP_PUBLISHER_CN, BRIDGE_CN, HOST_CN, ROUTER_CN])
    configs = {
        "router": secure_config_text(pki[ROUTER_CN], listen=[ROUTER], members=[HOST_CN], mode="router"),
        # the bridge's file is a plain secured peer trusting the router; --via-router makes it the router's client
        "bridge": secure_config_text(pki[BRIDGE_CN], mocap_publishers=[ROUTER_CN], bridges=[ROUTER_CN],
                                     members=[ROUTER_CN]),
        "mocap": secure_router_client_text(pki[MOCAP_PUBLISHER_CN], ROUTER),
        "host": secure_router_client_text(pki[HOST_CN], ROUTER),
    }
    for name, text in configs.items():
        (tmp_path / f"{name}.json5").write_text(text)
    cfg = {name: str(tmp_path / f"{name}.json5") for name in configs}
    procs = []
    try:
        procs.append(_in_namespace(flight_ns, str(tmp_path), "router", zenoh_config=cfg["router"],
                                   extra=["--as-router"]))
        procs.append(_in_namespace(mocap_ns, str(tmp_path), "bridge", body="cf1", zenoh_config=cfg["bridge"],
                                   vehicle=f"udpout:{FLIGHT_PC}:{VEHICLE_PORT}", extra=["--via-router", ROUTER]))
        procs.append(_in_namespace(mocap_ns, str(tmp_path), "mocap publisher", body="cf1", source="motioncapture",
                                   system="mock", zenoh_config=cfg["mocap"],
                                   extra=["--publish-only", "--mock-pose", ",".join(map(str, MOCK_POSE))]))
        host = subprocess.run(["ip", "netns", "exec", flight_ns, sys.executable, "-c", _HOST_CHILD, cfg["host"],
                               FLIGHT_PC, str(VEHICLE_PORT), "3.0"], capture_output=True, text=True, timeout=60)
        assert host.returncode == 0, host.stderr[-800:]
        seen = json.loads(host.stdout)
    finally:
        codes = [p.stop() for p in reversed(procs)]
    bridge_log = procs[1].stderr_text
    assert codes == [0, 0, 0], [p.stderr_text[-300:] for p in procs]
    tracking = [s for s in seen["states"] if s["status"] == "tracking"]
    assert len(tracking) > 100, f"{len(seen['states'])} states at the host"  # 3 s of the 100 Hz mock, via the router
    for s in tracking:  # the host's walking poses never reached the bridge: the estimate sits on the mock body
        assert s["pos"] == pytest.approx(MOCK_POSE, abs=1e-3) and s["body"] == "cf1"
    assert len(seen["odometry"]) > 100 and seen["odometry"][-1] == pytest.approx((2.0, 1.0, -3.0), abs=1e-3)  # NED
    assert "rejected 0," in bridge_log and "malformed 0," in bridge_log, bridge_log[-400:]
