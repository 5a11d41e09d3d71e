"""`hil gateway`'s refusals: one `error:` line, exit 2 for a bad URI, exit 1 (nothing armed) for an unreachable Crazyflie."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest
from crtp_support import crtp_server

pytestmark = pytest.mark.integration


def _gateway(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil", "gateway", *args], capture_output=True, text=True, timeout=timeout)


def _one_error_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    return lines[0]


@pytest.mark.parametrize("uri", ["radio://0/80/2M/ZZZZ", "radio://0/300/2M", "usb://x", "udp://127.0.0.1", "tcp://1.2.3.4:5"])
def test_a_malformed_uri_is_exit_2(uri, instance):
    r = _gateway("--crazyflie", uri, "--instance", str(instance))
    assert r.returncode == 2
    assert uri in _one_error_line(r)


def test_no_crazyradio_is_exit_1():
    r = _gateway("--crazyflie", "radio://0/80/2M/E7E7E7E7E7", "--instance", "39")
    assert r.returncode == 1
    assert "Crazyradio" in _one_error_line(r) and "nothing was armed" in r.stderr


def test_a_silent_crazyflie_is_exit_1_after_the_timeout(instance):
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 19850 + instance))  # takes the packets, never answers
    try:
        r = _gateway("--crazyflie", f"udp://127.0.0.1:{19850 + instance}", "--instance", str(instance), "--timeout", "1")
    finally:
        silent.close()
    assert r.returncode == 1
    assert "no answer within 1 s" in _one_error_line(r)


def test_a_firmware_too_old_is_exit_1(instance, monkeypatch, tmp_path):
    from firmware_model.crtp import platform

    monkeypatch.setattr(platform, "PROTOCOL_VERSION", 10)  # before the supervisor port (12)
    with crtp_server(instance):
        r = _gateway("--crazyflie", f"udp://127.0.0.1:{19850 + instance}", "--instance", str(instance),
                     "--cache", str(tmp_path))
    assert r.returncode == 1
    assert "firmware too old: CRTP protocol 10" in _one_error_line(r)
