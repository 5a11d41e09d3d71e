"""`hil bridge` as a user runs it: ready line, signals, the motioncapture mock source, bad input."""

import json
import os
import signal
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.pose import PoseFormat, parse_pose, parse_pose_binary, pose_key, split_frame  # noqa: E402
from firmware_model.wire.ready import BRIDGE_READY  # noqa: E402
from firmware_model.wire.zenoh_session import loopback_config_text, open_session  # noqa: E402
from hil.cli import main  # noqa: E402
from hil.fly.children import bridge_argv, spawn_bridge  # noqa: E402

pytestmark = pytest.mark.integration


def write_config(tmp_path, name, **endpoints):
    path = tmp_path / name
    path.write_text(loopback_config_text(**endpoints))
    return str(path)


def test_mock_mocap_system_reaches_the_vehicle_and_sigterm_stops_cleanly(tmp_path, instance):
    zport, body = ports(instance).fabric_host, f"cf{1 + instance}"
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports(instance).api_local}")
    cfg = write_config(tmp_path, "bridge.json5", listen=[f"tcp/127.0.0.1:{zport}"])
    proc = spawn_bridge(instance=instance, zenoh_config=cfg, source="motioncapture", system="mock",
                        extra=["--mock-pose", "0.4,-0.3,1.2", "--mock-rate", "100"])
    watcher = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    raw = []
    sub = watcher.declare_subscriber(f"mocap/{body}/pose", lambda s: raw.append(json.loads(s.payload.to_bytes())))
    try:
        assert proc.ready_line == f"{BRIDGE_READY} body {body} -> udpout:127.0.0.1:{ports(instance).api_local}"
        odo = None
        for _ in range(200):
            m = rx.recv_match(type="ODOMETRY", blocking=True, timeout=2.0)
            if m is not None and m.quality == 100:
                odo = m
                break
        assert odo is not None, "no ODOMETRY from the mock system"
        assert (odo.x, odo.y, odo.z) == pytest.approx((-0.3, 0.4, -1.2), abs=1e-3)  # NED of (0.4, -0.3, 1.2)
        deadline = time.monotonic() + 5
        while not raw and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        rc = proc.stop()
        sub.undeclare()
        watcher.close()
        rx.close()
    assert rc == 0
    assert raw and raw[-1]["pos"] == pytest.approx([0.4, -0.3, 1.2], abs=1e-6)  # raw poses published on zenoh too
    assert f"bridge: stopped: {body} received" in proc.stderr_text


def test_sigint_also_stops_the_bridge_with_exit_0(tmp_path, instance):
    cfg = write_config(tmp_path, "b.json5", listen=[f"tcp/127.0.0.1:{ports(instance).fabric_host}"])
    proc = spawn_bridge(instance=instance, zenoh_config=cfg)
    proc.proc.send_signal(signal.SIGINT)
    assert proc.proc.wait(10) == 0
    assert proc.stop() == 0
    assert "error" not in proc.stderr_text and f"bridge: stopped: cf{1 + instance}" in proc.stderr_text


def run_hil(capsys, *args):
    # in-process: the same main() the console script runs, without paying an interpreter start per case
    rc = main(["bridge", *args])
    return rc, capsys.readouterr().err


def test_a_broken_zenoh_config_is_one_error_line_naming_the_file(tmp_path, capsys, instance):
    bad = tmp_path / "lab.json5"
    bad.write_text("{ mode: 'bogus' }")
    rc, err = run_hil(capsys, "--instance", str(instance), "--zenoh-config", str(bad))
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(bad) in lines[0]


@pytest.mark.parametrize("args, field", [
    (["--source", "motioncapture"], "--system"),
    (["--system", "vicon"], "--system"),
    (["--source", "motioncapture", "--system", "vicon"], "--host"),
    (["--body", "a/b"], "--body"),
    (["--vehicle", "nonsense:xyz"], "--vehicle"),
    (["--via-router", "192.168.1.10"], "--via-router"),
    (["--as-router", "--via-router", "tcp/127.0.0.1:7447"], "--as-router"),
    (["--as-router", "--source", "motioncapture", "--system", "mock"], "--as-router"),
])
def test_bad_options_are_refused_with_exit_2_naming_the_option(tmp_path, capsys, args, field, instance):
    cfg = write_config(tmp_path, "c.json5", listen=[f"tcp/127.0.0.1:{ports(instance).fabric_host}"])
    rc, err = run_hil(capsys, "--instance", str(instance), "--zenoh-config", cfg, *args)
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0]


def test_the_readme_zenoh_configs_are_valid_zenoh_json5(tmp_path):
    import re

    from firmware_model.wire.zenoh_session import make_config

    readme = (os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + "/mocap_bridge/README.md")
    blocks = re.findall(r"```json5\n(.*?)```", open(readme).read(), re.S)
    assert len(blocks) == 5
    for k, text in enumerate(blocks):
        path = tmp_path / f"readme{k}.json5"
        path.write_text(text)
        make_config(str(path))  # raises InputError naming the file if zenoh refuses it


def _frame_first(payload: bytes):
    return parse_pose_binary(split_frame(payload)[0][1])


@pytest.mark.parametrize("fmt", ["json", "binary", "frame"])
def test_publish_only_mocap_pc_puts_raw_poses_on_zenoh_without_a_vehicle_link(tmp_path, instance, fmt):
    zport, body = ports(instance).fabric_host, f"cf{1 + instance}"
    cfg = write_config(tmp_path, "pc.json5", listen=[f"tcp/127.0.0.1:{zport}"])
    proc = spawn_bridge(instance=instance, zenoh_config=cfg, source="motioncapture", system="mock",
                        extra=["--publish-only", "--mock-pose", "1,2,3", "--pose-format", fmt])
    watcher = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    raw = []
    key = pose_key(body, PoseFormat(fmt))
    parse = {"json": parse_pose, "binary": parse_pose_binary, "frame": _frame_first}[fmt]
    sub = watcher.declare_subscriber(key, lambda s: raw.append({"pos": list(parse(s.payload.to_bytes()).pos)}))
    try:
        assert proc.ready_line == f"{BRIDGE_READY} body {body} -> zenoh {key}"
        deadline = time.monotonic() + 5
        while not raw and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        rc = proc.stop()
        sub.undeclare()
        watcher.close()
    assert rc == 0 and raw and raw[-1]["pos"] == [1.0, 2.0, 3.0]
    assert "published" in proc.stderr_text


def test_sigterm_ends_a_bridge_stuck_connecting_to_an_absent_mocap_system(tmp_path, instance):
    # OptiTrack's connect retries for ever inside the SDK: the signal must still end the process
    import subprocess

    cfg = write_config(tmp_path, "s.json5", listen=[f"tcp/127.0.0.1:{ports(instance).fabric_host}"])
    proc = subprocess.Popen(bridge_argv(instance=instance, zenoh_config=cfg, source="motioncapture", system="optitrack",
                                        host="127.0.0.1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stderr.readline().startswith("bridge: connecting to optitrack at 127.0.0.1")
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == -signal.SIGTERM
        assert BRIDGE_READY not in proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
