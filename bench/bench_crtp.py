"""Benchmark the Crazyflie path: gateway setpoint latency (MAVLink in -> CRTP out), CRTP rate, cflib connect time.

Processes: `hil emulate --face crtp` (instance 27) and `hil gateway` (instance 26) with a UDP relay in
this process between them, which timestamps every CRTP packet the gateway sends. A pymavlink client
arms the gateway, takes off, switches to OFFBOARD and streams SET_POSITION_TARGET_LOCAL_NED, each with
a unique east (lab x) coordinate, a tenth of a millimetre apart, so the relay can match each CRTP position setpoint to the
MAVLink message it came from. Figures, each with its baseline:

- latency p50/p99 (target p99 < 2 ms) against the floor of this measurement: one loopback datagram
  sent and received in one thread (the relay hop's own cost);
- CRTP setpoints/s the gateway sustains with MAVLink setpoints offered at 500 Hz, against that offer;
- cflib connect time to the emulator with a cached TOC (target < 2 s), against the first, uncached connect.
"""

from __future__ import annotations

import logging
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import EMULATE_READY, GATEWAY_READY
from hil.fly.children import emulator_argv, gateway_argv

os.environ.setdefault("MAVLINK20", "1")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EMU, GW = 27, 26  # instances: emulator CRTP on 19850+27, the relay on 19850+26, gateway MAVLink on 14540+26


def _pct(vals: list[float], q: float) -> float:
    v = sorted(vals)
    return v[min(len(v) - 1, int(q * (len(v) - 1) + 0.5))] if v else float("nan")


def _start(argv: list[str], ready: str) -> subprocess.Popen:
    p = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONPATH=ROOT))
    end = time.monotonic() + 120
    while time.monotonic() < end:
        line = p.stdout.readline()
        if line.startswith(ready):
            threading.Thread(target=lambda: [None for _ in p.stdout], daemon=True).start()
            return p
        if not line and p.poll() is not None:
            break
    raise RuntimeError(f"hil {argv[3]} did not start")


class Relay:
    """UDP relay gateway <-> emulator; records (monotonic time, x) of each CRTP position setpoint passing."""

    def __init__(self, listen: int, target: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", listen))
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.connect(("127.0.0.1", target))
        self.client = None
        self.seen: list[tuple[float, float]] = []
        self.crtp_out = 0
        self.kinds: dict = {}
        self.stop = False
        threading.Thread(target=self._down, daemon=True).start()
        threading.Thread(target=self._up, daemon=True).start()

    def _down(self) -> None:
        self.sock.settimeout(0.2)
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(64)
            except socket.timeout:
                continue
            now = time.monotonic()
            self.client = addr
            self.crtp_out += 1
            self.kinds[(data[0] >> 4, data[1] if len(data) > 1 else -1)] = self.kinds.get((data[0] >> 4, data[1] if len(data) > 1 else -1), 0) + 1
            if len(data) >= 18 and data[0] >> 4 == 7 and data[1] == 7:  # generic setpoint, positionType
                self.seen.append((now, struct.unpack_from("<f", data, 2)[0]))
            self.up.send(data)

    def _up(self) -> None:
        self.up.settimeout(0.2)
        while not self.stop:
            try:
                data = self.up.recv(64)
            except (socket.timeout, ConnectionRefusedError):
                continue
            if self.client:
                self.sock.sendto(data, self.client)


def _loopback_hop(port: int, n: int = 2000) -> list[float]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo.bind(("127.0.0.1", port))
    out = []
    for _ in range(n):
        t0 = time.monotonic()
        s.sendto(b"x", ("127.0.0.1", port))
        echo.recvfrom(8)
        out.append(time.monotonic() - t0)
    s.close()
    echo.close()
    return out


def _offboard(m, sysid: int, relay: Relay, rate_hz: float, seconds: float) -> tuple[list[float], int]:
    sent: dict[int, float] = {}
    mask = 0b0000_1101_1111_1000  # position only (3576): velocity, acceleration, yaw rate ignored
    k = 0
    start = time.monotonic()
    n0 = len(relay.seen)
    out0 = relay.crtp_out
    while time.monotonic() - start < seconds:
        k += 1
        x = k * 1e-4
        sent[k] = time.monotonic()
        m.mav.set_position_target_local_ned_send(0, sysid, 1, 1, mask, 0.0, x, -0.5, 0, 0, 0, 0, 0, 0, 0, 0)
        time.sleep(max(0.0, start + k / rate_hz - time.monotonic()))
    time.sleep(0.2)
    lat = [t - sent[round(x / 1e-4)] for t, x in relay.seen[n0:] if round(x / 1e-4) in sent]
    return lat, relay.crtp_out - out0


def _connect_times(uri: str) -> tuple[float, float]:
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    logging.getLogger("cflib").setLevel(logging.CRITICAL)
    cflib.crtp.init_drivers()
    cache = tempfile.mkdtemp(prefix="kickflight-bench-cflib-")
    out = []
    for _ in range(2):
        t0 = time.monotonic()
        with SyncCrazyflie(uri, cf=Crazyflie(rw_cache=cache)) as scf:
            scf.wait_for_params()
            out.append(time.monotonic() - t0)
    return out[0], out[1]


def main(argv: list[str]) -> int:
    from pymavlink import mavutil

    emu = _start(emulator_argv(face="crtp", instance=EMU), EMULATE_READY)
    procs = [emu]
    try:
        uncached, cached = _connect_times(f"udp://127.0.0.1:{19850 + EMU}")
        print(f"cflib connect (TOC cached): {cached * 1000:8.1f} ms   [baseline: uncached {uncached * 1000:.1f} ms; target < 2000 ms]")
        hop = _loopback_hop(19850 + 30)
        relay = Relay(19850 + GW, 19850 + EMU)
        gw = _start(gateway_argv(crazyflie=ports(GW).crtp_uri, instance=GW), GATEWAY_READY)
        procs.append(gw)
        m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{14540 + GW}")
        m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        sysid = 1 + GW
        time.sleep(1.0)
        m.mav.command_long_send(sysid, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
        m.mav.command_long_send(sysid, 1, 22, 0, 0, 0, 0, 0, 0, 0, float("nan"))  # takeoff
        time.sleep(4.0)
        _offboard(m, sysid, relay, 50.0, 1.2)  # the stream OFFBOARD needs before the switch
        m.mav.command_long_send(sysid, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)  # DO_SET_MODE OFFBOARD
        time.sleep(0.3)
        while (msg := m.recv_match(type="STATUSTEXT", blocking=False)) is not None:
            print(f"  (gateway: {msg.text})")
        lat, _ = _offboard(m, sysid, relay, 50.0, 5.0)
        ms = [v * 1000 for v in lat]
        print(f"setpoint MAVLink in -> CRTP out: p50 {_pct(ms, .5):.3f} ms  p99 {_pct(ms, .99):.3f} ms  (n={len(ms)})   "
              f"[baseline: loopback datagram p50 {_pct(hop, .5) * 1000:.3f} ms p99 {_pct(hop, .99) * 1000:.3f} ms; target p99 < 2 ms]")
        seconds = 3.0
        lat, n_out = _offboard(m, sysid, relay, 500.0, seconds)
        print(f"CRTP setpoints sustained: {len(lat) / seconds:7.1f} /s, all CRTP out {n_out / seconds:.1f} /s   "
              f"[baseline: MAVLink setpoints offered 500 /s]")
        m.mav.command_long_send(sysid, 1, 21, 0, 0, 0, 0, 0, 0, 0, 0)  # land
        time.sleep(1.0)
        relay.stop = True
    finally:
        for p in reversed(procs):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
