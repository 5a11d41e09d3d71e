"""zenoh secured (issue 14, item 5): loopback by default, mutual TLS, access control on mocap/** and kickflight/**.

Before: no authentication, access control or TLS; fake poses from another session moved a
vehicle to x = -3.55 m, and without a config every process listened on all interfaces with
multicast scouting. Real zenoh sessions over tls/127.0.0.1, a real in-process bridge (filter,
plausibility gate, MAVLink to a bound UDP port), certificates made by openssl at test time.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from contextlib import contextmanager

import pytest
from zenoh_pki import make_pki

from firmware_model.wire.ready import BRIDGE_READY, EMULATE_READY
from firmware_model.wire.zenoh_session import (
    BRIDGE_CN,
    LOOPBACK_LISTEN,
    MOCAP_PUBLISHER_CN,
    loopback_config_text,
    make_config,
    open_session,
    secure_config_text,
)
from hil.fly.children import bridge_argv, emulator_argv
from mocap_bridge.bridge import Bridge, Route

HOST_CN = "kickflight-host"
pytestmark = pytest.mark.integration


def test_a_session_without_config_listens_on_loopback_only_and_does_not_scout():
    cfg = make_config(None)
    assert json.loads(cfg.get_json("listen/endpoints")) == [LOOPBACK_LISTEN]
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    written = json.loads(loopback_config_text(connect=["tcp/127.0.0.1:17400"]))
    assert written["listen"]["endpoints"] == [LOOPBACK_LISTEN] and written["scouting"]["multicast"]["enabled"] is False


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    files = make_pki(d / "lab", [MOCAP_PUBLISHER_CN, BRIDGE_CN, HOST_CN])
    files["rogue"] = make_pki(d / "rogue", [MOCAP_PUBLISHER_CN], ca_name="rogue-ca")[MOCAP_PUBLISHER_CN]
    return files


def _session(tmp_path, pki, name, cfg_name=None, **kw):
    path = tmp_path / f"{cfg_name or name}.json5"
    path.write_text(secure_config_text(pki[name], members=[HOST_CN], **kw))
    return open_session(str(path))


@contextmanager
def _fabric(tmp_path, pki, instance, attacker: str, publishers=(MOCAP_PUBLISHER_CN,)):
    """Yield (states seen by the host, stop): a bridge hub, the mocap publisher, the host, and an attacker."""
    port = 17600 + instance
    body = f"cf{1 + instance}"
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 14580 + instance))  # where the bridge's MAVLink lands (never read)
    hub = _session(tmp_path, pki, BRIDGE_CN, listen=[f"tls/127.0.0.1:{port}"], mocap_publishers=publishers)
    sessions = [hub]
    stop = threading.Event()
    bridge = Bridge(hub, [Route(body, f"udpout:127.0.0.1:{14580 + instance}", sysid=1 + instance)],
                    log=lambda line: None).start()
    try:
        connect = [f"tls/127.0.0.1:{port}"]
        mocap = _session(tmp_path, pki, MOCAP_PUBLISHER_CN, connect=connect)
        host = _session(tmp_path, pki, HOST_CN, connect=connect, mocap_publishers=publishers)
        evil = _session(tmp_path, pki, attacker, cfg_name="attacker", connect=connect)
        sessions += [mocap, host, evil]
        states: list[list[float]] = []
        host.declare_subscriber(f"kickflight/{body}/state", lambda s: states.append(json.loads(s.payload.to_bytes())["pos"]))
        time.sleep(0.5)  # links up, declarations propagated

        def publish() -> None:
            t0 = time.monotonic()
            k = 0
            while not stop.is_set():
                k += 1
                t = time.monotonic() - t0
                pose = {"t": t, "pos": [0.1, 0.2, 1.0], "quat": [1, 0, 0, 0]}
                mocap.put(f"mocap/{body}/pose", json.dumps(pose).encode())
                # the attack of the issue: a pose walking away slowly enough to pass the plausibility gate
                fake = {"t": t + 0.001, "pos": [0.1 - 0.004 * k, 0.2, 1.0], "quat": [1, 0, 0, 0]}
                evil.put(f"mocap/{body}/pose", json.dumps(fake).encode())
                time.sleep(0.01)

        th = threading.Thread(target=publish, daemon=True)
        th.start()
        yield states, bridge.stats
        stop.set()
        th.join(2.0)
    finally:
        stop.set()
        bridge.stop()
        for s in reversed(sessions):
            s.close()
        vehicle.close()


def _run(tmp_path, pki, instance, attacker, publishers=(MOCAP_PUBLISHER_CN,)):
    with _fabric(tmp_path, pki, instance, attacker, publishers) as (states, stats):
        time.sleep(1.5)
        body_stats = next(iter(stats().values()))
    assert len(states) > 20, "the legitimate mocap must flow through the secured fabric"
    return min(p[0] for p in states), body_stats


@pytest.mark.parametrize("attacker", [HOST_CN, "rogue"], ids=["member-without-rights", "forged-cn-rogue-ca"])
def test_a_publisher_without_rights_cannot_move_the_estimate(tmp_path, pki, instance, attacker):
    lowest_x, stats = _run(tmp_path, pki, instance, attacker)
    assert lowest_x > 0.05, f"the attacker moved the bridge's estimate to x = {lowest_x:.2f} m"
    assert stats.rejected == 0  # nothing reached the plausibility gate but the real poses


def test_the_same_attack_moves_the_estimate_when_the_publisher_is_granted_mocap(tmp_path, pki, instance):
    # the control: the ACL is what stops the attack (granting the host mocap/** lets the walk through)
    lowest_x, _ = _run(tmp_path, pki, instance, HOST_CN, publishers=(MOCAP_PUBLISHER_CN, HOST_CN))
    assert lowest_x < 0.0


def test_emulate_and_bridge_without_configs_meet_on_loopback(instance, tmp_path):
    # without files: no scouting any more, so the processes of instance N meet on its rendezvous ports
    import subprocess

    from fly_support import ROOT, env

    emu = subprocess.Popen(emulator_argv(instance=instance, mocap="zenoh", speed=2.0), cwd=ROOT, env=env(),
                           stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    bridge = None
    try:
        assert emu.stdout.readline().startswith(EMULATE_READY)
        bridge = subprocess.Popen(bridge_argv(instance=instance), cwd=ROOT,
                                  env=env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
        assert bridge.stdout.readline().startswith(BRIDGE_READY)
        time.sleep(2.0)
    finally:
        try:
            if bridge is not None:
                bridge.terminate()
                try:
                    _, err = bridge.communicate(timeout=15)
                except subprocess.TimeoutExpired:  # a bridge that ignores SIGTERM fails the test, and dies
                    bridge.kill()
                    bridge.wait()
                    raise
        finally:
            emu.terminate()
            emu.wait(15)
    received = int(err.split(" received ")[1].split(",")[0])
    assert received > 50, err  # the virtual mocap's poses reached the bridge
