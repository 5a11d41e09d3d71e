"""The mocap bridge: put -> datagram latency, sustained rate without loss, Kalman update cost.

Set-up, all on loopback: this process publishes ``mocap/<body>/pose`` on a
zenoh peer session and receives the vehicle's UDP port itself; the bridge runs
as its own process (``python -m hil bridge``, or a small child with one Bridge
of 10 routes for the multi-body case), as in a flight. Latency is
``time.perf_counter()`` (CLOCK_MONOTONIC, shared by processes) at the put to
the same clock when the ODOMETRY datagram carrying that sample's time_usec
arrives. Baseline, side by side: the same put to a plain zenoh subscriber in
another process (no filter, no MAVLink), timestamped on arrival and sent back
over UDP the same way, so both paths pay the same receive side.

Targets (issue 16): 10 bodies at 360 Hz with no loss and p99 < 1 ms on
loopback; 1 body p99 within 1.5x of raw zenoh. Beside the wall figures, the
receiving process's CPU per sample (all threads, from /proc), and the cost of
each stage of the sample path in-process (wall and thread CPU); filter
accuracy against the raw samples. Usage: ``python -m bench bridge [--seconds=S] [--rounds=R]``.
"""

from __future__ import annotations

import json
import math
import os
import random
import selectors
import socket
import subprocess
import sys
import tempfile
import threading
import time

import bench
from firmware_model.wire.ports import ports

os.environ.setdefault("MAVLINK20", "1")

INSTANCE = 36  # and 37: UDP 14616/14617 (no other benchmark: emulate 29, fly 39); zenoh 17480..17482, below the fabric
ZPORT = 17480
MULTI_UDP_BASE = 14700  # 10 bodies: 14700..14709, outside every emulator instance's ports

_ECHO_CHILD = r"""
import socket, sys, time
from firmware_model.wire.zenoh_session import open_session
port, udp = int(sys.argv[1]), int(sys.argv[2])
s = open_session(listen=[f"tcp/127.0.0.1:{port}"], scouting=False)
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sub = s.declare_subscriber("mocap/echo/pose", lambda smp: sock.sendto(smp.payload.to_bytes(), ("127.0.0.1", udp)))
print("ready", flush=True)
sys.stdin.read()
sub.undeclare()
s.close()
"""

_MULTI_CHILD = r"""
import sys
from firmware_model.wire.zenoh_session import open_session
from mocap_bridge.bridge import Bridge, Route
port, base, n = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
s = open_session(listen=[f"tcp/127.0.0.1:{port}"], scouting=False)
routes = [Route(f"b{k}", f"udpout:127.0.0.1:{base + k}", sysid=1 + k) for k in range(n)]
b = Bridge(s, routes, log=lambda line: None).start()
print("ready", flush=True)
sys.stdin.read()
b.stop()
s.close()
"""


def _cpu_s(pid: int) -> float:
    """Return the user + system CPU time (s) process ``pid`` has used so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:  # utime, stime: fields 14 and 15, counted after the ")" of the name
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100.0 * (len(xs) - 1))))]


class _Receiver:
    """One blocking receiver thread over UDP ports: arrival time of every datagram, parsed after timestamping.

    One thread for all ports (selectors), so ten bodies do not mean ten threads fighting for the GIL
    in the measuring process.
    """

    def __init__(self, *ports: int) -> None:
        self.socks = []
        self.sel = selectors.DefaultSelector()
        for port in ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            sock.bind(("127.0.0.1", port))
            sock.setblocking(False)
            self.sel.register(sock, selectors.EVENT_READ, port)
            self.socks.append(sock)
        self.raw: list[tuple[float, int, bytes]] = []  # (arrival, port, datagram)
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _ in self.sel.select(timeout=0.2):
                now = time.perf_counter()
                try:
                    data = key.fileobj.recv(65536)
                except BlockingIOError:
                    continue
                self.raw.append((now, key.data, data))

    def close(self) -> None:
        self._stop.set()
        self._th.join()
        self.sel.close()
        for sock in self.socks:
            sock.close()

    def odometry_times(self, port: int | None = None) -> dict[int, float]:
        """Return time_usec -> arrival of every ODOMETRY with quality 100 (an accepted sample) [on ``port``]."""
        from pymavlink.dialects.v20 import common

        parser = common.MAVLink(None)
        parser.robust_parsing = True
        out: dict[int, float] = {}
        for arrival, where, data in self.raw:
            if port is not None and where != port:
                continue
            for m in parser.parse_buffer(data) or ():
                if m.get_type() == "ODOMETRY" and m.quality == 100:
                    out.setdefault(m.time_usec, arrival)
        return out


def _end(child: subprocess.Popen) -> None:
    child.stdin.close()  # the child's cue to close its session and exit
    try:
        child.wait(10)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


def _child(code: str, *args: str) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", code, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    line = p.stdout.readline()
    if not line.startswith("ready"):
        raise RuntimeError(f"bench child failed to start: {line!r}")
    return p


def _publish(pubs: list, rate_hz: float, seconds: float, noise: float = 0.0005) -> dict[tuple[int, int], float]:
    """Put one pose per publisher per period at absolute deadlines; return (body, time_usec) -> put time."""
    rng = random.Random(0)
    puts: dict[tuple[int, int], float] = {}
    n = int(rate_hz * seconds)
    start = time.perf_counter() + 0.05
    for k in range(n):
        deadline = start + k / rate_hz
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        t = 1.0 + k / rate_hz  # sample clock; time_usec identifies the sample in the datagram
        usec = int(round(t * 1e6))
        for b, pub in enumerate(pubs):
            payload = json.dumps({"t": t, "pos": [0.1 * b + rng.gauss(0, noise), rng.gauss(0, noise), 1.0],
                                  "quat": [1.0, 0.0, 0.0, 0.0]}).encode()
            puts[(b, usec)] = time.perf_counter()
            pub.put(payload)
    return puts


def _stats_row(name: str, lat_s: list[float], sent: int, got: int, cpu_s: float = math.nan) -> list[str]:
    cpu = f"{cpu_s / max(1, sent) * 1e6:.0f}"  # the far end's CPU per sample, all its threads (zenoh's included)
    if not lat_s:
        return [name, "-", "-", "-", f"{got}/{sent}", "100%", cpu]
    us = [x * 1e6 for x in lat_s]
    loss = 100.0 * (sent - got) / sent
    return [name, f"{_pct(us, 50):.0f}", f"{_pct(us, 99):.0f}", f"{max(us):.0f}", f"{got}/{sent}", f"{loss:.2f}%", cpu]


Run = tuple[list[float], int, int, float]  # latencies (s), samples expected, samples received, CPU s of the far end


def bench_baseline(seconds: float, rate: float) -> Run:
    """Raw zenoh put -> subscriber in another process -> UDP back: no filter, no MAVLink."""
    from firmware_model.wire.zenoh_session import open_session

    rx = _Receiver(ports(INSTANCE).api_local)
    child = _child(_ECHO_CHILD, str(ZPORT), str(ports(INSTANCE).api_local))
    s = open_session(connect=[f"tcp/127.0.0.1:{ZPORT}"], scouting=False)
    try:
        pub = s.declare_publisher("mocap/echo/pose")
        time.sleep(0.5)
        _publish([pub], 120.0, 0.5)  # warm-up
        rx.raw.clear()
        cpu0 = _cpu_s(child.pid)
        puts = _publish([pub], rate, seconds)
        time.sleep(0.3)
        cpu = _cpu_s(child.pid) - cpu0
        arrivals = {}
        for arrival, _, data in rx.raw:
            usec = int(round(json.loads(data)["t"] * 1e6))
            arrivals.setdefault(usec, arrival)
        lat = [arrivals[u] - puts[(0, u)] for (_, u) in puts if u in arrivals]
        return lat, len(puts), len(lat), cpu
    finally:
        s.close()
        _end(child)
        rx.close()


def bench_bridge_process(seconds: float, rate: float, dispatch: str) -> Run:
    """`hil bridge` as a child: put -> ODOMETRY datagram, one body."""
    from firmware_model.wire.zenoh_session import loopback_config_text, open_session
    from hil.child_process import spawn_bridge

    with tempfile.TemporaryDirectory() as tmp:
        cfg = os.path.join(tmp, "z.json5")
        with open(cfg, "w") as fh:
            fh.write(loopback_config_text(listen=[f"tcp/127.0.0.1:{ZPORT + 1}"]))
        rx = _Receiver(ports(INSTANCE + 1).api_local)
        proc = spawn_bridge(instance=INSTANCE + 1, zenoh_config=cfg, extra=["--dispatch", dispatch])
        s = open_session(connect=[f"tcp/127.0.0.1:{ZPORT + 1}"], scouting=False)
        try:
            pub = s.declare_publisher(f"mocap/cf{INSTANCE + 2}/pose")
            time.sleep(0.5)
            _publish([pub], 120.0, 0.5)  # warm-up
            time.sleep(0.4)  # let the warm-up track go lost, so the measured stream is one fresh track
            rx.raw.clear()
            cpu0 = _cpu_s(proc.pid)
            puts = _publish([pub], rate, seconds)
            time.sleep(0.3)
            cpu = _cpu_s(proc.pid) - cpu0
            arrivals = rx.odometry_times()
            lat = [arrivals[u] - t for (_, u), t in puts.items() if u in arrivals]
            # the first confirm_n - 1 samples of a track are not sent (acquiring): not a loss
            return lat, len(puts) - 2, len(lat), cpu
        finally:
            s.close()
            proc.stop()
            rx.close()


def bench_multi(seconds: float, bodies: int, rate: float) -> Run:
    """One bridge process with ``bodies`` routes, each body to its own UDP port."""
    from firmware_model.wire.zenoh_session import open_session

    base = MULTI_UDP_BASE
    rx = _Receiver(*(base + k for k in range(bodies)))
    child = _child(_MULTI_CHILD, str(ZPORT + 2), str(base), str(bodies))
    s = open_session(connect=[f"tcp/127.0.0.1:{ZPORT + 2}"], scouting=False)
    try:
        pubs = [s.declare_publisher(f"mocap/b{k}/pose") for k in range(bodies)]
        time.sleep(0.5)
        _publish(pubs, 120.0, 0.5)  # warm-up
        time.sleep(0.4)
        rx.raw.clear()
        cpu0 = _cpu_s(child.pid)
        puts = _publish(pubs, rate, seconds)
        time.sleep(0.3)
        cpu = _cpu_s(child.pid) - cpu0
        lat = []
        for b in range(bodies):
            arrivals = rx.odometry_times(base + b)
            lat += [arrivals[u] - t for (bb, u), t in puts.items() if bb == b and u in arrivals]
        return lat, len(puts) - 2 * bodies, len(lat), cpu
    finally:
        s.close()
        _end(child)
        rx.close()


def bench_stages(n: int = 5000) -> list[list[str]]:
    """Mean wall and CPU (thread_time) µs per sample of each stage of the bridge's sample path, in order."""
    from firmware_model.wire.pose import encode_pose, parse_pose
    from mocap_bridge.bridge import Bridge, Route
    from mocap_bridge.track import Track
    from mocap_bridge.vehicle_link import VehicleLink

    rng = random.Random(1)
    payloads = [encode_pose(1.0 + k / 360.0, (rng.gauss(0, 5e-4), 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)) for k in range(n)]
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))  # the datagrams go somewhere real, and are dropped unread
    link = VehicleLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}", sysid=1)
    body = type("B", (), {"route": Route("b0", "")})()
    track = Track()
    names = ["parse_pose (JSON)", "Track.update (filterpy KF + gate)", "VehicleLink.send (ODOMETRY)",
             "state JSON encode"]
    acc = [[0.0, 0.0] for _ in names]
    steps = (parse_pose, track.update, lambda e: link.send(e) or e, lambda e: Bridge._state_doc(body, e, time.time()))
    try:
        for p in payloads:
            stamps = [(time.perf_counter(), time.thread_time())]
            for step in steps:
                p = step(p)  # each stage's output is the next one's input
                stamps.append((time.perf_counter(), time.thread_time()))
            for i in range(len(names)):
                acc[i][0] += stamps[i + 1][0] - stamps[i][0]
                acc[i][1] += stamps[i + 1][1] - stamps[i][1]
    finally:
        link.close()
        sink.close()
    rows = [[name, f"{w / n * 1e6:.1f}", f"{c / n * 1e6:.1f}"] for name, (w, c) in zip(names, acc)]
    rows.append(["total", f"{sum(a[0] for a in acc) / n * 1e6:.1f}", f"{sum(a[1] for a in acc) / n * 1e6:.1f}"])
    return rows


def bench_accuracy() -> list[list[str]]:
    """3-D RMS error of the filter against the raw samples on a known noisy path (as tests/test_mocap_track.py)."""

    from firmware_model.wire.pose import PoseSample
    from mocap_bridge.track import FilterConfig, Track

    rows = []
    for noise in (0.0005, 0.002):
        rng = random.Random(3)
        track = Track(FilterConfig(noise_m=noise))
        w = 2 * math.pi * 0.5
        sums = [0.0, 0.0, 0.0, 0.0]
        prev = None
        n = 0
        for k in range(1200):
            t = k / 120.0 + rng.uniform(-0.0005, 0.0005)
            p = (0.2 * math.sin(w * t), 0.1 * math.cos(w * t), 1.0 + 0.06 * math.sin(2 * w * t))
            v = (0.2 * w * math.cos(w * t), -0.1 * w * math.sin(w * t), 0.12 * w * math.cos(2 * w * t))
            m = tuple(a + rng.gauss(0.0, noise) for a in p)
            est = track.update(PoseSample(t, m, (1.0, 0.0, 0.0, 0.0)))
            if k > 120:
                d = [(m[i] - prev[1][i]) / (t - prev[0]) for i in range(3)]
                sums[0] += sum((est.pos[i] - p[i]) ** 2 for i in range(3))
                sums[1] += sum((m[i] - p[i]) ** 2 for i in range(3))
                sums[2] += sum((est.vel[i] - v[i]) ** 2 for i in range(3))
                sums[3] += sum((d[i] - v[i]) ** 2 for i in range(3))
                n += 1
            prev = (t, m)
        r = [math.sqrt(x / n) for x in sums]
        rows.append([f"{noise * 1e3:.1f} mm noise, 120 Hz", f"{r[0] * 1e3:.2f}", f"{r[1] * 1e3:.2f}",
                     f"{r[2]:.3f}", f"{r[3]:.3f}", f"{r[2] / r[3]:.2f}"])
    return rows


def _table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    for r in [header] + rows:
        print("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))


def main(argv: list[str]) -> None:
    """Print the latency/rate table, the Kalman cost table and the filter accuracy table."""
    seconds, rounds = 3.0, 3
    for a in argv:
        if a.startswith("--seconds="):
            seconds = float(a.split("=", 1)[1])
        if a.startswith("--rounds="):
            rounds = int(a.split("=", 1)[1])
    paths = [
        ("baseline: zenoh put -> subscriber, 360 Hz", lambda: bench_baseline(seconds, 360.0)),
        ("hil bridge (callback), 1 body, 360 Hz", lambda: bench_bridge_process(seconds, 360.0, "callback")),
        ("hil bridge (thread), 1 body, 360 Hz", lambda: bench_bridge_process(seconds, 360.0, "thread")),
        ("Bridge, 10 bodies, 120 Hz each", lambda: bench_multi(seconds, 10, 120.0)),
        ("Bridge, 10 bodies, 360 Hz each", lambda: bench_multi(seconds, 10, 360.0)),
    ]
    # rounds interleave the paths, so load from other processes on a shared machine falls on all of them
    pooled: dict[str, list] = {name: [[], 0, 0, 0.0] for name, _ in paths}
    for _ in range(rounds):
        for name, run in paths:
            lat, expected, got, cpu = run()
            acc = pooled[name]
            acc[0] += lat
            acc[1] += expected
            acc[2] += got
            acc[3] += cpu
    rows = [_stats_row(name, *pooled[name]) for name, _ in paths]
    print(f"put -> datagram latency on loopback, {rounds} interleaved rounds of {seconds:.0f} s per path "
          "(target p99 < 1000 us, no loss)")
    print(f"(load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; cpu us/sample: the receiving "
          "process, all threads)")
    _table(["path", "p50 us", "p99 us", "max us", "received", "loss", "cpu us/sample"], rows)
    base50, base99 = (float(rows[0][1]), float(rows[0][2])) if rows[0][2] != "-" else (math.nan, math.nan)
    for r in rows[1:]:
        if r[2] != "-":
            print(f"  {r[0]}: p50 {float(r[1]) / base50:.1f}x, p99 {float(r[2]) / base99:.1f}x the raw zenoh baseline")
    print()
    one, multi = pooled[paths[1][0]], pooled[paths[4][0]]
    if rows[0][2] != "-" and one[0] and multi[0]:
        bench.target("bridge 1 body 360 Hz p99 / raw zenoh p99", _pct(one[0], 99) * 1e6 / base99, 1.5,
                     higher_is_better=False)
        bench.target("bridge 10 bodies 360 Hz p99 [us]", _pct(multi[0], 99) * 1e6, 1000.0, higher_is_better=False)
        bench.target("bridge 10 bodies 360 Hz loss [%]", 100.0 * (multi[1] - multi[2]) / multi[1], 0.0,
                     higher_is_better=False)
    print()
    print("sample path per stage, in-process, one body (wall under load includes waiting for a core)")
    _table(["stage", "wall us", "cpu us"], bench_stages())
    print()
    print("filter accuracy, 3-D RMS on a 0.2 m / 0.5 Hz path (baseline: raw samples, finite differences)")
    _table(["case", "pos mm", "raw mm", "vel m/s", "diff m/s", "vel ratio"], bench_accuracy())
