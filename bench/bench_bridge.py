"""The mocap bridge: put -> datagram latency, sustained rate without loss, Kalman update cost.

Set-up, all on loopback, three processes per path, each doing one thing:

- the *publisher*, a child of its own (``_publisher``), puts ``mocap/<body>/pose`` on a zenoh session at
  absolute deadlines, payloads encoded before the run, and notes ``time.perf_counter()`` just before each
  put. It runs no other Python thread, so nothing contends with it for its GIL.
- the *far end* under test: ``python -m hil bridge`` (one body), a child with one Bridge of N routes (N
  bodies), or, for the baseline, a plain zenoh subscriber per body whose callback runs on zenoh's thread
  exactly as the bridge's do (``Callback(indirect=False)``) and sends the payload back over UDP unchanged:
  no filter, no MAVLink.
- this process only receives: one thread (the main one) that sleeps and every 10 ms reads what the UDP
  ports queued, each datagram with the kernel's receive stamp (SO_TIMESTAMPNS, against the publisher's
  ``time.time()`` just before the put); it parses nothing until the run is over. It never wakes for a
  datagram, so it never preempts the far end that just sent one (on 2 cores, a receiver woken per
  datagram ran on the sender's core between its sends: py-spy showed 40 % of the bridge's samples inside
  ``sendto``). ``--wake-receiver`` blocks on the sockets instead and prints, beside the kernel stamp, when
  the receiver got to each datagram (``perf_counter()``, CLOCK_MONOTONIC, as the publisher's).

The baseline and the bridge go through the same publisher, the same receiver and the same zenoh
topology, so the ratio between them is the bridge's own cost. The publisher is a process of its own
(a receiver thread beside it would wait for the publisher's GIL) and the baseline's subscriber runs no
Python thread of its own: either would skew the comparison.

Targets: 1 body p99 within 1.5x of raw zenoh; 10 bodies at 360 Hz with no loss, p99 and CPU
per sample within 2x of raw zenoh's, on the binary, closed-form path. The 10-body rows add one
lever each (the filterpy step as before, the closed-form step, binary poses, two processes, frames of all
bodies), and frames have a raw-zenoh baseline of their own (one sample per frame, a datagram per body).
No row subscribes to the bridges' state except "state subscribed" (this process subscribes to every
``kickflight/*/state``, as ``hil fly`` does to its vehicle's): a bridge formats a state only for a subscriber.
Beside the wall figures, the far end's CPU per delivered sample (all threads, from /proc, counted until it
has caught up), and the cost of each stage of the sample path in-process (wall and thread CPU); filter
accuracy against the raw samples.
Usage: ``python -m bench bridge [--seconds=S] [--rounds=R] [--all] [--wake-receiver] [--nice=N]``
(``--all`` adds the thread dispatch and 10 bodies at 120 Hz; ``--nice=-10`` runs the far ends and publishers of
every path, baselines included, at that priority, so that on a machine shared with other jobs each gets the CPU
it needs and the latencies show the paths rather than the queue for a core).
"""

from __future__ import annotations

import json
import math
import os
import random
import selectors
import socket
import struct
import subprocess
import sys
import tempfile
import time

import bench
from bench import bridge_inprocess

os.environ.setdefault("MAVLINK20", "1")

INSTANCE = 36  # hil bridge --instance (its default ports are not used: --vehicle and --zenoh-config are given)
ZPORT = 17480  # zenoh: 17480..17489 (one per far-end process), below the fabric of hil fly
UDP_BASE = 14700  # body k -> UDP 14700 + k, outside every emulator instance's ports
WARM_T0, RUN_T0 = 1.0, 100.0  # sample clocks of the warm-up and the measured run: time_usec tells them apart
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # linux/asm-generic/socket.h; SCM_TIMESTAMPNS is the same
_TIMESPEC = struct.Struct("@qq")

_ECHO_CHILD = r"""
import socket, sys
import zenoh
from firmware_model.wire.pose import PoseFormat, frame_name, pose_key, split_frame
from firmware_model.wire.zenoh_session import open_session
port, base, n, fmt = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), PoseFormat(sys.argv[4])
s = open_session(listen=[f"tcp/127.0.0.1:{port}"], scouting=False)
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
def echo(addr):
    return lambda smp: sock.sendto(smp.payload.to_bytes(), addr)
# on zenoh's receiving thread, as the bridge's callbacks (mocap_bridge/bridge.py): the same dispatch
if fmt is PoseFormat.FRAME:  # one sample per frame: each body's pose to its own port, as the bridge splits it
    to = {frame_name(f"b{k}"): ("127.0.0.1", base + k) for k in range(n)}
    def on_frame(smp):
        for name, pose in split_frame(smp.payload.to_bytes()):
            sock.sendto(pose, to[name])
    subs = [s.declare_subscriber(pose_key("", fmt), zenoh.handlers.Callback(on_frame, indirect=False))]
else:
    subs = [s.declare_subscriber(pose_key(f"b{k}", fmt), zenoh.handlers.Callback(echo(("127.0.0.1", base + k)),
                                                                                 indirect=False)) for k in range(n)]
print("ready", flush=True)
sys.stdin.read()
for sub in subs:
    sub.undeclare()
s.close()
"""

_MULTI_CHILD = r"""
import sys
from firmware_model.wire.zenoh_session import open_session
from mocap_bridge.bridge import Bridge, Route
from mocap_bridge.track import FilterConfig, KalmanStep
port, base, bodies, dispatch, step = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4], sys.argv[5]
s = open_session(listen=[f"tcp/127.0.0.1:{port}"], scouting=False)
routes = [Route(f"b{k}", f"udpout:127.0.0.1:{base + k}", sysid=1 + k) for k in map(int, bodies.split(","))]
b = Bridge(s, routes, dispatch=dispatch, config=FilterConfig(step=KalmanStep(step)), log=lambda line: None).start()
print("ready", flush=True)
sys.stdin.read()
b.stop()
s.close()
"""

_PUB_CHILD = "import sys; from bench.bench_bridge import _publisher; _publisher(sys.argv[1:])"


def _cpu_s(pid: int) -> float:
    """Return the user + system CPU time (s) process ``pid`` has used so far (Linux /proc)."""
    with open(f"/proc/{pid}/stat") as fh:  # utime, stime: fields 14 and 15, counted after the ")" of the name
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _pct(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100.0 * (len(xs) - 1))))]


def _payloads(t0: float, rate_hz: float, count: int, bodies: int, fmt: str = "json",
              noise: float = 0.0005) -> list[list[bytes]]:
    from firmware_model.wire.pose import encode_frame_binary, encode_pose_binary

    rng = random.Random(0)
    if fmt == "frame":  # one payload per instant: all the bodies' poses
        return [[encode_frame_binary([(f"b{b}", t0 + k / rate_hz, (0.1 * b + rng.gauss(0, noise), rng.gauss(0, noise),
                                                                   1.0), (1.0, 0.0, 0.0, 0.0)) for b in range(bodies)])]
                for k in range(count)]
    if fmt == "binary":
        return [[encode_pose_binary(t0 + k / rate_hz, (0.1 * b + rng.gauss(0, noise), rng.gauss(0, noise), 1.0),
                                    (1.0, 0.0, 0.0, 0.0)) for b in range(bodies)] for k in range(count)]
    return [[json.dumps({"t": t0 + k / rate_hz, "pos": [0.1 * b + rng.gauss(0, noise), rng.gauss(0, noise), 1.0],
                         "quat": [1.0, 0.0, 0.0, 0.0]}).encode() for b in range(bodies)] for k in range(count)]


def _put_at_deadlines(pubs: list, frames: list[list[bytes]], rate_hz: float) -> list[tuple[float, float]]:
    """Put frame k at start + k / rate_hz (absolute deadlines, no drift); return (perf_counter, time.time) per put."""
    stamps = []
    perf, wall, sleep = time.perf_counter, time.time, time.sleep
    start = perf() + 0.05
    for k, frame in enumerate(frames):
        delay = start + k / rate_hz - perf()
        if delay > 0:
            sleep(delay)
        for pub, payload in zip(pubs, frame):
            stamps.append((perf(), wall()))
            pub.put(payload)
    return stamps


def _wait_idle(pids: list[int], window_s: float = 0.2, idle_cpu_s: float = 0.005, limit_s: float = 20.0) -> None:
    """Return once the processes used under ``idle_cpu_s`` of CPU in a ``window_s`` (or after ``limit_s``).

    Without it a far end that cannot keep up is charged only the CPU it got before the report (its share of
    the machine, not its demand), and its CPU per sample looks smaller the further behind it is.
    """
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        before = sum(map(_cpu_s, pids))
        time.sleep(window_s)
        if sum(map(_cpu_s, pids)) - before < idle_cpu_s:
            return


def _publisher(argv: list[str]) -> None:
    """The publisher child: warm up, put the measured run, print put times and the far ends' CPU as JSON.

    argv: zenoh ports (comma-separated, one per far-end process), bodies, rate (Hz), seconds, the far ends'
    pids (comma-separated), pose format (json | binary).
    """
    from firmware_model.wire.pose import PoseFormat, pose_key
    from firmware_model.wire.zenoh_session import open_session

    ports, bodies, rate, seconds = argv[0].split(","), int(argv[1]), float(argv[2]), float(argv[3])
    far_pids, fmt = [int(p) for p in argv[4].split(",")], argv[5]
    session = open_session(connect=[f"tcp/127.0.0.1:{p}" for p in ports], scouting=False)
    try:
        keys = [pose_key(f"b{b}", PoseFormat(fmt)) for b in range(bodies)]
        pubs = [session.declare_publisher(k) for k in dict.fromkeys(keys)]  # a frame: one publisher for all
        warm = _payloads(WARM_T0, 120.0, 60, bodies, fmt)
        run = _payloads(RUN_T0, rate, int(rate * seconds), bodies, fmt)
        time.sleep(0.5)  # the far end's subscription reaches this session
        _put_at_deadlines(pubs, warm, 120.0)
        time.sleep(0.4)  # the warm-up track goes lost: the measured stream is one fresh track
        cpu0 = sum(map(_cpu_s, far_pids))
        stamps = _put_at_deadlines(pubs, run, rate)
        if len(pubs) == 1 and bodies > 1:  # frames: each body's sample went with its frame's put
            stamps = [st for st in stamps for _ in range(bodies)]
        time.sleep(0.3)  # the last datagrams arrive
        _wait_idle(far_pids)  # a far end that fell behind is still at work: its CPU counts until it caught up
        cpu = sum(map(_cpu_s, far_pids)) - cpu0
        usecs = [int(round((RUN_T0 + k / rate) * 1e6)) for k in range(len(run))]
        puts = [[b, usecs[i // bodies], *stamps[i]] for i, b in enumerate(b for _ in run for b in range(bodies))]
        sys.stdout.write(json.dumps({"puts": puts, "cpu": cpu}))
        sys.stdout.flush()
    finally:
        session.close()


def _udp_socket(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    sock.bind(("127.0.0.1", port))
    sock.setblocking(False)
    return sock


def _receive(socks: dict[int, socket.socket], publisher: subprocess.Popen, poll_s: float) -> tuple[list, dict]:
    """Receive until the publisher reports; return [(port, datagram, perf arrival, kernel stamp)] and its report.

    ``poll_s`` > 0: sleep, and read whatever the sockets queued every ``poll_s`` seconds (the arrival is the
    kernel's stamp; this process never wakes for a datagram, so it never preempts the far end that sent it).
    ``poll_s`` = 0: block in ``select`` on the sockets and stamp each datagram when this process gets to it.
    """
    sel = selectors.DefaultSelector()
    if not poll_s:
        for port, sock in socks.items():
            sel.register(sock, selectors.EVENT_READ, port)
    sel.register(publisher.stdout, selectors.EVENT_READ, None)
    got: list[tuple[int, bytes, float, float]] = []
    perf = time.perf_counter

    def drain(port: int, sock: socket.socket) -> None:
        while True:
            now = perf()
            try:
                data, anc, _, _ = sock.recvmsg(65536, 64)
            except BlockingIOError:
                return
            kernel = math.nan
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack(raw[:_TIMESPEC.size])
                    kernel = sec + nsec * 1e-9
            got.append((port, data, now, kernel))

    try:
        while True:
            ready = sel.select(timeout=poll_s or None)
            if poll_s:
                for port, sock in socks.items():
                    drain(port, sock)
            for key, _ in ready:
                if key.data is None:  # the publisher is done: its report, then EOF
                    report = json.loads(publisher.stdout.read() or b"{}")
                    publisher.wait(10)
                    for port, sock in socks.items():
                        drain(port, sock)
                    return got, report
                drain(key.data, key.fileobj)
    finally:
        sel.close()


def _sample_usec_echo(data: bytes) -> list[int]:
    from firmware_model.wire.pose import parse_pose, parse_pose_binary

    return [int(round((parse_pose(data) if data[:1] == b"{" else parse_pose_binary(data)).t * 1e6))]


def _sample_usec_odometry():
    from pymavlink.dialects.v20 import common

    parser = common.MAVLink(None)
    parser.robust_parsing = True

    def usecs(data: bytes) -> list[int]:
        # quality 100: the estimate of an accepted sample (coasted ones carry a predicted time)
        return [m.time_usec for m in parser.parse_buffer(data) or () if m.get_type() == "ODOMETRY" and m.quality == 100]
    return usecs


# latencies (s) to the kernel's stamp and to the receiver's; samples expected, received; CPU s of the far end
Run = tuple[list[float], list[float], int, int, float]


POLL_S = 0.01  # the receiver's period (s) unless --wake-receiver
NICE = 0  # --nice=N: the far ends and the publisher of every path run at this nice value (negative: root only)


def _renice(pid: int) -> None:
    """Give every thread of ``pid`` the nice value NICE (Linux: a nice value is per thread, inherited by new ones)."""
    if NICE:
        for tid in os.listdir(f"/proc/{pid}/task"):
            os.setpriority(os.PRIO_PROCESS, int(tid), NICE)


def _measure(far_pids: list[int], zports: list[int], bodies: int, rate: float, seconds: float,
             decode, unsent_per_body: int, fmt: str = "json") -> Run:
    socks = {UDP_BASE + b: _udp_socket(UDP_BASE + b) for b in range(bodies)}
    try:
        pub = subprocess.Popen([sys.executable, "-c", _PUB_CHILD, ",".join(map(str, zports)), str(bodies), str(rate),
                                str(seconds), ",".join(map(str, far_pids)), fmt],
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
        for pid in (*far_pids, pub.pid):
            _renice(pid)
        got, report = _receive(socks, pub, POLL_S)
    finally:
        for sock in socks.values():
            sock.close()
    if "puts" not in report:
        raise RuntimeError(f"bench publisher failed (exit {pub.returncode})")
    first: dict[tuple[int, int], tuple[float, float]] = {}
    for port, data, now, kernel in got:
        for usec in decode(data):
            first.setdefault((port - UDP_BASE, usec), (now, kernel))
    lat_k, lat_u = [], []
    for b, usec, put_perf, put_wall in report["puts"]:
        hit = first.get((b, usec))
        if hit is not None:
            lat_u.append(hit[0] - put_perf)
            if not math.isfinite(hit[1]):
                raise RuntimeError("no SO_TIMESTAMPNS receive stamp on this system")
            lat_k.append(hit[1] - put_wall)
    # the first confirm_n - 1 samples of a bridge track are not sent (acquiring): not a loss
    return lat_k, lat_u, len(report["puts"]) - unsent_per_body * bodies, len(lat_k), report["cpu"]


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


def bench_baseline(seconds: float, bodies: int, rate: float, port: int = ZPORT, fmt: str = "json") -> Run:
    """Raw zenoh: put -> subscriber (callback on zenoh's thread) in another process -> UDP back, per body."""
    child = _child(_ECHO_CHILD, str(port), str(UDP_BASE), str(bodies), fmt)
    try:
        return _measure([child.pid], [port], bodies, rate, seconds, _sample_usec_echo, 0, fmt)
    finally:
        _end(child)


def bench_bridge_process(seconds: float, rate: float, dispatch: str) -> Run:
    """`hil bridge` as a child: put -> ODOMETRY datagram, one body."""
    from firmware_model.wire.zenoh_session import loopback_config_text
    from hil.fly.children import spawn_bridge

    port = ZPORT + (1 if dispatch == "callback" else 2)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = os.path.join(tmp, "z.json5")
        with open(cfg, "w") as fh:
            fh.write(loopback_config_text(listen=[f"tcp/127.0.0.1:{port}"]))
        proc = spawn_bridge(instance=INSTANCE, body="b0", vehicle=f"udpout:127.0.0.1:{UDP_BASE}", zenoh_config=cfg,
                            extra=["--dispatch", dispatch])
        try:
            return _measure([proc.pid], [port], 1, rate, seconds, _sample_usec_odometry(), 2)
        finally:
            proc.stop()


def bench_multi(seconds: float, bodies: int, rate: float, dispatch: str = "callback", step: str = "closed-form",
                fmt: str = "json", processes: int = 1, state_subscribed: bool = False) -> Run:
    """``processes`` bridge processes sharing ``bodies`` routes (body k in process k % processes), one UDP port each.

    ``step`` is the track's KalmanStep, ``fmt`` the publisher's pose format (the bridges take both).
    ``state_subscribed``: this process subscribes to every ``kickflight/*/state`` (as ``hil fly`` does to its
    vehicle's), so the bridges format and send each state; without it no state subscriber exists and the bridges
    publish none.
    """
    from firmware_model.wire.zenoh_session import open_session

    ports = [ZPORT + 5 + i for i in range(processes)]
    children = []
    states = [0]
    watcher = None
    try:
        for i, port in enumerate(ports):
            mine = ",".join(str(k) for k in range(bodies) if k % processes == i)
            children.append(_child(_MULTI_CHILD, str(port), str(UDP_BASE), mine, dispatch, step))
        if state_subscribed:
            import zenoh

            def count(_sample: zenoh.Sample) -> None:
                states[0] += 1
            watcher = open_session(connect=[f"tcp/127.0.0.1:{p}" for p in ports], scouting=False)
            watcher.declare_subscriber("kickflight/*/state", zenoh.handlers.Callback(count, indirect=False))
        run = _measure([c.pid for c in children], ports, bodies, rate, seconds, _sample_usec_odometry(), 2, fmt)
        if state_subscribed and states[0] < run[3]:
            raise RuntimeError(f"state subscriber got {states[0]} states for {run[3]} estimates")
        return run
    finally:
        if watcher is not None:
            watcher.close()
        for c in children:
            _end(c)


def _stats_row(name: str, rounds: list[Run], woken: bool) -> list[str]:
    lat = [x * 1e6 for r in rounds for x in r[0]]
    sent, got, cpu_s = sum(r[2] for r in rounds), sum(r[3] for r in rounds), sum(r[4] for r in rounds)
    cpu = f"{cpu_s / max(1, got) * 1e6:.0f}"  # the far end's CPU per sample it delivered, all its threads
    if not lat:
        return [name, "-", "-", "-", "-", "-", f"{got}/{sent}", "100%", cpu]
    per_round = "/".join(f"{_pct(r[0], 99) * 1e6:.0f}" if r[0] else "-" for r in rounds)
    user = f"{_pct([x * 1e6 for r in rounds for x in r[1]], 99):.0f}" if woken else "-"
    loss = 100.0 * (sent - got) / sent
    return [name, f"{_pct(lat, 50):.0f}", f"{_pct(lat, 99):.0f}", f"{max(lat):.0f}", per_round, user,
            f"{got}/{sent}", f"{loss:.2f}%", cpu]


def _table(header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    for r in [header] + rows:
        print("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))))


BASE1, ONE = "baseline: raw zenoh, 1 body, 360 Hz", "hil bridge, 1 body, 360 Hz"
BASE10, BASE10_BIN = "baseline: raw zenoh, 10 bodies, 360 Hz each", "baseline: raw zenoh, 10 bodies, binary poses"
MULTI_FILTERPY = "Bridge, 10 bodies, JSON, filterpy step (before)"
MULTI_JSON = "Bridge, 10 bodies, JSON, closed-form step"
MULTI = "Bridge, 10 bodies, binary, closed-form step"
MULTI_2 = "2 Bridge processes x 5 bodies, binary, closed-form"
MULTI_STATE = "Bridge, 10 bodies, binary, closed-form, state subscribed"
BASE10_FRAME = "baseline: raw zenoh, 10 bodies in frames (1 sample per frame)"
MULTI_FRAME = "Bridge, 10 bodies in frames, closed-form step"


def _paths(seconds: float, every: bool) -> list:
    """Return (name, run) per path: the baselines, then the bridge with one lever more per row."""
    paths = [
        (BASE1, lambda: bench_baseline(seconds, 1, 360.0)),
        (ONE, lambda: bench_bridge_process(seconds, 360.0, "callback")),
        (BASE10, lambda: bench_baseline(seconds, 10, 360.0, port=ZPORT + 4)),
        (BASE10_BIN, lambda: bench_baseline(seconds, 10, 360.0, port=ZPORT + 3, fmt="binary")),
        (MULTI_FILTERPY, lambda: bench_multi(seconds, 10, 360.0, step="filterpy")),
        (MULTI_JSON, lambda: bench_multi(seconds, 10, 360.0)),
        (MULTI, lambda: bench_multi(seconds, 10, 360.0, fmt="binary")),
        (MULTI_STATE, lambda: bench_multi(seconds, 10, 360.0, fmt="binary", state_subscribed=True)),
        (MULTI_2, lambda: bench_multi(seconds, 10, 360.0, fmt="binary", processes=2)),
        (BASE10_FRAME, lambda: bench_baseline(seconds, 10, 360.0, port=ZPORT + 8, fmt="frame")),
        (MULTI_FRAME, lambda: bench_multi(seconds, 10, 360.0, fmt="frame")),
    ]
    if every:
        paths += [
            ("hil bridge --dispatch thread, 1 body, 360 Hz", lambda: bench_bridge_process(seconds, 360.0, "thread")),
            ("Bridge, 10 bodies, 120 Hz each", lambda: bench_multi(seconds, 10, 120.0)),
        ]
    return paths


def _targets(runs: dict) -> None:
    """Record issue 16's 1-body target and issue 25's 10-body targets (the binary, closed-form path)."""
    def pooled(name: str) -> list[float]:
        return [x for r in runs[name] for x in r[0]]

    def cpu(name: str) -> float:
        return sum(r[4] for r in runs[name]) / max(1, sum(r[3] for r in runs[name]))

    if pooled(BASE1) and pooled(ONE):
        bench.target("bridge 1 body 360 Hz p99 / raw zenoh p99", _pct(pooled(ONE), 99) / _pct(pooled(BASE1), 99),
                     1.5, higher_is_better=False)
    if pooled(BASE10) and pooled(MULTI):
        bench.target("bridge 10 bodies 360 Hz p99 / raw zenoh p99", _pct(pooled(MULTI), 99) / _pct(pooled(BASE10), 99),
                     2.0, higher_is_better=False)
        bench.target("bridge 10 bodies 360 Hz CPU per sample / raw zenoh's", cpu(MULTI) / cpu(BASE10), 2.0,
                     higher_is_better=False)
        sent, got = sum(r[2] for r in runs[MULTI]), sum(r[3] for r in runs[MULTI])
        bench.target("bridge 10 bodies 360 Hz loss [%]", 100.0 * (sent - got) / sent, 0.0, higher_is_better=False)
    if pooled(BASE10) and pooled(MULTI_STATE):  # the same with every state formatted and sent to a subscriber
        bench.target("bridge 10 bodies 360 Hz, state subscribed, p99 / raw zenoh p99",
                     _pct(pooled(MULTI_STATE), 99) / _pct(pooled(BASE10), 99), 2.0, higher_is_better=False)
        bench.target("bridge 10 bodies 360 Hz, state subscribed, CPU per sample / raw zenoh's",
                     cpu(MULTI_STATE) / cpu(BASE10), 2.0, higher_is_better=False)


def main(argv: list[str]) -> None:
    """Print the latency/rate table, the Kalman cost table and the filter accuracy table."""
    seconds, rounds, every = 3.0, 3, "--all" in argv
    for a in argv:
        if a.startswith("--seconds="):
            seconds = float(a.split("=", 1)[1])
        if a.startswith("--rounds="):
            rounds = int(a.split("=", 1)[1])
    paths = _paths(seconds, every)
    global POLL_S, NICE
    NICE = next((int(a.split("=", 1)[1]) for a in argv if a.startswith("--nice=")), 0)
    woken = "--wake-receiver" in argv
    if woken:
        POLL_S = 0.0
    # rounds interleave the paths, so load from other processes on a shared machine falls on all of them
    runs: dict[str, list[Run]] = {name: [] for name, _ in paths}
    load = os.getloadavg()[0]
    for _ in range(rounds):
        for name, run in paths:
            runs[name].append(run())
    rows = {name: _stats_row(name, runs[name], woken) for name, _ in paths}
    print(f"put -> datagram latency on loopback, {rounds} interleaved rounds of {seconds:.0f} s per path "
          "(targets, issue 25: 10 bodies p99 and cpu/sample <= 2x raw zenoh's, no loss)")
    print(f"(load average at start: {load:.2f} on {os.cpu_count()} CPUs. Publisher, far end and receiver are three "
          "processes; latency: put to the receive socket's kernel stamp; the receiver "
          + ("blocks on the sockets, 'woken p99': when it got to each datagram" if woken else
             f"reads every {POLL_S * 1e3:.0f} ms and never wakes for a datagram")
          + "; cpu: the far end's, all threads, per sample"
          + (f"; far ends and publisher at nice {NICE})" if NICE else ")"))
    _table(["path", "p50 us", "p99 us", "max us", "p99 per round", "woken p99", "received", "loss",
            "cpu us/sample"], list(rows.values()))
    versus = [(ONE, BASE1)] + [(n, BASE10) for n in (MULTI_FILTERPY, MULTI_JSON, MULTI, MULTI_STATE, MULTI_2,
                                                      MULTI_FRAME)]
    for name, base in versus + [(MULTI_FRAME, BASE10_FRAME)] + [(n, BASE1) for n, _ in paths[11:12]]:
        r, b = rows[name], rows[base]
        if r[2] != "-" and b[2] != "-":
            print(f"  {name}: p50 {float(r[1]) / float(b[1]):.1f}x, p99 {float(r[2]) / float(b[2]):.1f}x, "
                  f"cpu/sample {float(r[8]) / float(b[8]):.1f}x {b[0].split(': ', 1)[1]}")
    print()
    _targets(runs)
    print()
    print("sample path per stage, in-process, one body (wall under load includes waiting for a core; "
          "spaced: 1/360 s between samples, cold caches)")
    _table(["stage", "wall us", "cpu us", "spaced cpu us"], bridge_inprocess.bench_stages())
    print()
    print("the levers' stages side by side, in-process, one body (same samples)")
    _table(["stage", "wall us", "cpu us", "spaced cpu us"], bridge_inprocess.bench_alternatives())
    print()
    print("vectorised filtering: the measurement update of a frame of 10 bodies, in-process, hot")
    _table(["update", "cpu us per body"], bridge_inprocess.bench_vectorised())
    print()
    print("filter accuracy, 3-D RMS on a 0.2 m / 0.5 Hz path (baseline: raw samples, finite differences)")
    _table(["case", "pos mm", "raw mm", "vel m/s", "diff m/s", "vel ratio"], bridge_inprocess.bench_accuracy())
