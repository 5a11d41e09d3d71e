"""The bridge under load: poses at kHz while its watchdog ticks and heartbeats, then stopped mid-stream.

zenoh objects may not be used from two threads at once when one of the uses
is ``undeclare`` (pyo3: "RuntimeError: Already mutably borrowed"); these
tests stop the bridge while samples are in flight, many times, and require
that no error of any kind was reported. Each test's instance (the ``instance``
fixture) gives the UDP port standing in for the vehicle and the zenoh port.
"""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import BRIDGE_READY
from firmware_model.wire.zenoh_session import loopback_config_text, open_session
from hil.fly.children import bridge_argv
from mocap_bridge.bridge import Bridge, Route

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parent.parent


@contextmanager
def vehicle_port(instance: int):
    """Bind the UDP port the bridge sends to, so its datagrams land somewhere (never read: the kernel drops)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", ports(instance).api_local))
    try:
        yield
    finally:
        sock.close()


@contextmanager
def flood(zport: int, body: str):
    """Publish poses of ``body`` as fast as one thread can (several kHz) from a peer connected to ``zport``."""
    session = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    pub = session.declare_publisher(f"mocap/{body}/pose")
    states: list[bytes] = []
    sub = session.declare_subscriber(f"kickflight/{body}/state", lambda s: states.append(s.payload.to_bytes()))
    stop = threading.Event()

    def run() -> None:
        k = 0
        while not stop.is_set():
            k += 1
            pub.put(json.dumps({"t": k * 0.001, "pos": [0.1, 0.2, 1.0], "quat": [1, 0, 0, 0]}).encode())

    th = threading.Thread(target=run, name="flood", daemon=True)
    th.start()
    try:
        yield states
    finally:
        stop.set()
        th.join(5.0)
        sub.undeclare()
        pub.undeclare()
        session.close()


def test_stopping_an_in_process_bridge_mid_stream_never_errors(instance):
    zport = ports(instance).fabric_host
    body = f"cf{1 + instance}"
    session = open_session(listen=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    log: list[str] = []
    try:
        with vehicle_port(instance), flood(zport, body) as states:
            deadline = time.monotonic() + 10.0
            cycles = received = 0
            while cycles < 40 and time.monotonic() < deadline:
                # a 1 ms watchdog that heartbeats every tick: it and the callbacks contend for the body
                route = Route(body, ports(instance).vehicle_url, sysid=1 + instance)
                bridge = Bridge(session, [route], log=log.append, tick_s=0.001, heartbeat_s=0.001,
                                dispatch="thread" if cycles % 2 else "callback")
                bridge.start()
                time.sleep(0.03)
                received += bridge.stats()[body].received
                bridge.stop()
                cycles += 1
            assert cycles == 40 and received > 40 and states  # samples flowed through every kind of cycle
    finally:
        session.close()
    errors = [line for line in log if "error" in line]
    assert errors == [], errors


def _bridge(tmp_path: Path, instance: int, zport: int, *extra: str) -> subprocess.Popen:
    cfg = tmp_path / f"bridge{instance}.json5"
    cfg.write_text(loopback_config_text(listen=[f"tcp/127.0.0.1:{zport}"]))
    cmd = bridge_argv(instance=instance, zenoh_config=str(cfg), extra=extra)
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith(BRIDGE_READY), (line, proc.stderr.read() if proc.poll() is not None else "")
    return proc


def _stop_and_check(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> str:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        raise AssertionError(f"the bridge did not stop: {err}") from None
    assert proc.returncode == 0, err
    for bad in ("internal error", "watchdog error", "borrowed", "Traceback", "error:"):
        assert bad not in err, err
    return err


def test_hil_bridge_stopped_while_poses_flood_in_exits_0_without_errors(tmp_path, instance):
    zport = ports(instance).fabric_host
    body = f"cf{1 + instance}"
    with vehicle_port(instance):
        for sig in (signal.SIGTERM, signal.SIGINT):
            proc = _bridge(tmp_path, instance, zport)
            try:
                with flood(zport, body) as states:
                    deadline = time.monotonic() + 10.0
                    while len(states) < 200 and time.monotonic() < deadline:  # the bridge is busy filtering
                        time.sleep(0.01)
                    assert len(states) >= 200
                    err = _stop_and_check(proc, sig)  # mid-stream: callbacks in flight while it stops
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.communicate()
            assert f"bridge: stopped: {body} received" in err, err


def test_mock_mocap_source_at_2khz_stops_cleanly(tmp_path, instance):
    zport = ports(instance).fabric_host
    with vehicle_port(instance):
        proc = _bridge(tmp_path, instance, zport, "--source", "motioncapture", "--system", "mock",
                       "--mock-pose", "0,0,1", "--mock-rate", "2000")
        try:
            time.sleep(1.0)  # the reader thread puts, the bridge filters, the watchdog heartbeats
            err = _stop_and_check(proc)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    assert f"bridge: stopped: cf{1 + instance} received" in err, err
