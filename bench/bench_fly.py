"""Setpoint timing of `hil fly`: send jitter at video rate and setpoint-to-vehicle latency, vs a sleep loop.

Four 30 Hz setpoint sessions of ``--seconds`` each (default 60) over real UDP
on loopback, one after the other:

- **kickflight**: `hil.vehicle.client.MavlinkClient` (receive thread, 1 Hz
  GCS heartbeat, tlog recording, signing off) paced by
  `hil.session.scheduler.Scheduler` on absolute deadlines, exactly as a session
  streams (``Session._send_at``): sleep until the spin would start (``SPIN_S``,
  2 ms before the deadline), encode and pack the frame holding the link, spin
  to the deadline (yielding the GIL but for the last ``HOLD_S``, 0.25 ms), sendto;
- **pack after**: the same, but the frame is encoded and packed after the spin
  (the baseline that packing before the spin is compared with);
- **sleep only**: pack after, with ``spin_s=0`` (slices of sleep ending on the deadline);
- **sleep loop**: the same client paced by a naive ``time.sleep(1/fps)`` loop.

The "vehicle" is a separate process: a raw UDP socket that speaks first
(a heartbeat a second, as PX4) and timestamps every SET_POSITION_TARGET_LOCAL_NED
on arrival with CLOCK_MONOTONIC, which the host's send stamps share
(``time.monotonic_ns`` is system-wide on Linux). Reported:

- send call lateness: deadline to the moment the send starts (what the pacing
  controls; packed ahead, only sendto is left then), and the send's own duration
  (packed after: pymavlink's encode, CRC and pack, sendto, tlog record, ~0.27 ms at
  30 Hz, where caches are cold at every frame, against ~0.01 ms in a hot loop);
- send lateness against the absolute schedule t0 + k/fps (p50/p99/max, ms):
  when the datagram is out (the socket write returned; the bench stamps it
  there); the sleep loop's drift accumulates, so its lateness grows without bound;
- deadline -> vehicle: the datagram's arrival at the vehicle socket after its
  deadline, the figure a vehicle sees;
- period error | t_k - t_{k-1} - 1/fps | (p50/p99/max, ms);
- latency send -> arrival at the vehicle socket (p50/p99/max, ms);
- the host's CPU use (user+system time / wall time, % of one core).

Targets: lateness p99 < 1 ms, latency p99 < 2 ms on loopback; lateness p99 < 0.2 ms with the
hybrid sleep-then-spin, its CPU cost reported.
Usage: ``python -m bench fly [--seconds S]``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import resource
import socket
import struct
import tempfile
import threading
import time

import bench
from firmware_model.wire.ports import ports

PORT = ports(39).api_target  # instance 39: no other benchmark uses it (emulate 29, bridge 36-37)
FPS = 30.0


def _vehicle(port: int, seconds: float, out) -> None:
    """The raw UDP vehicle: heartbeat at 1 Hz to the host, stamp every setpoint on arrival."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as m

    mav = m.MAVLink(None, srcSystem=100, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    hb = mav.heartbeat_encode(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                              6 << 16, m.MAV_STATE_ACTIVE).pack(mav)
    arrivals: list[tuple[int, int]] = []  # (sequence number carried in time_boot_ms, arrival ns)
    end = time.monotonic() + seconds
    next_hb = 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        if now >= next_hb:
            sock.sendto(hb, ("127.0.0.1", port))
            next_hb = now + 1.0
        try:
            data, _ = sock.recvfrom(2048)
        except socket.timeout:
            continue
        t_ns = time.monotonic_ns()
        # MAVLink 2: magic 0xFD, len, incompat, compat, seq, sys, comp, msgid (3 bytes LE), payload
        if len(data) >= 14 and data[0] == 0xFD:
            msgid = data[7] | (data[8] << 8) | (data[9] << 16)
            if msgid == m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                (boot_ms,) = struct.unpack_from("<I", data, 10)  # time_boot_ms is the first payload field
                arrivals.append((boot_ms, t_ns))
    out.send(arrivals)
    out.close()


def _pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def _stamp_writes(client) -> list[float]:
    """Return the list the client's socket writes from this thread (setpoints, not heartbeats) append their
    monotonic end to: the datagram is out when the write returns."""
    out_at: list[float] = []
    main, write = threading.get_ident(), client.conn.write

    def stamped_write(buf):
        n = write(buf)
        if threading.get_ident() == main:
            out_at.append(time.monotonic())
        return n

    client.conn.write = stamped_write
    return out_at


def _session(paced: str, seconds: float) -> dict[str, float]:
    """Run one setpoint session against a fresh vehicle process; return its figures."""
    from hil.session.scheduler import SPIN_S, Scheduler, SessionClock
    from hil.vehicle.client import MavlinkClient

    ctx = mp.get_context("spawn")
    recv_end, send_end = ctx.Pipe(duplex=False)
    tmp = tempfile.TemporaryDirectory(prefix="bench-fly-")
    client = MavlinkClient(f"udpin:0.0.0.0:{PORT}", tlog_path=os.path.join(tmp.name, "session.tlog"))
    proc = ctx.Process(target=_vehicle, args=(PORT, seconds + 3.0, send_end), daemon=True)
    proc.start()
    try:
        client.wait_heartbeat(10.0)
        out_at = _stamp_writes(client)
        clock = SessionClock(1.0)
        clock.start()
        sched = Scheduler(clock, spin_s=0.0 if paced == "sleep-only" else SPIN_S)
        n = int(seconds * FPS)
        sends: list[int] = []  # monotonic ns when the send starts (pack ahead: when only sendto is left)
        deadlines: list[int] = []  # monotonic ns of each frame's deadline
        late: list[float] = []  # deadline -> the datagram is out (its socket write returned)
        woke: list[float] = []  # deadline -> the send starts (what the pacing controls)
        ru0 = resource.getrusage(resource.RUSAGE_SELF)
        w0 = time.monotonic()
        t0 = clock.now() + 0.1
        base = time.monotonic() + 0.1
        for k in range(n):
            t = t0 + k / FPS
            if paced == "kickflight":  # as hil.session.session.Session._send_at: packed ahead, out at the deadline
                def at(t=t):
                    d = sched.wait_until(t)
                    woke.append(time.monotonic() - d)
                    sends.append(time.monotonic_ns())
                    return d
                sched.wait_until(t, spin=False)
                deadline = client.send_setpoint((0.0, 0.0, 1.0), time_boot_ms=k, at=at)
            else:
                if paced in ("pack-after", "sleep-only"):
                    deadline = sched.wait_until(t)
                else:
                    time.sleep(1.0 / FPS)
                    deadline = base + k / FPS
                woke.append(time.monotonic() - deadline)
                sends.append(time.monotonic_ns())
                client.send_setpoint((0.0, 0.0, 1.0), time_boot_ms=k)
            late.append(out_at[-1] - deadline)
            deadlines.append(int(deadline * 1e9))
        wall = time.monotonic() - w0
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        arrivals = dict(recv_end.recv()) if recv_end.poll(seconds + 10.0) else {}
    finally:
        client.close()
        proc.join(timeout=10.0)
        if proc.is_alive():
            proc.kill()
        tmp.cleanup()
    lat = [(arrivals[k] - sends[k]) / 1e6 for k in range(len(sends)) if k in arrivals]
    arrived_ms = [(arrivals[k] - deadlines[k]) / 1e6 for k in range(len(deadlines)) if k in arrivals]
    periods = [abs((sends[k] - sends[k - 1]) / 1e6 - 1000.0 / FPS) for k in range(1, len(sends))]
    late_ms = [abs(v) * 1000.0 for v in late]
    woke_ms = [abs(v) * 1000.0 for v in woke]
    call_ms = [(b - a) * 1000.0 for a, b in zip(woke, late)]
    cpu = (ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime) / wall * 100.0
    return {
        "sent": len(sends), "received": len(lat),
        "woke_p50": _pct(woke_ms, 0.5), "woke_p99": _pct(woke_ms, 0.99), "woke_max": max(woke_ms),
        "call_p50": _pct(call_ms, 0.5), "call_p99": _pct(call_ms, 0.99),
        "late_p50": _pct(late_ms, 0.5), "late_p99": _pct(late_ms, 0.99), "late_max": max(late_ms),
        "period_p50": _pct(periods, 0.5), "period_p99": _pct(periods, 0.99), "period_max": max(periods),
        "arr_p50": _pct(arrived_ms, 0.5), "arr_p99": _pct(arrived_ms, 0.99),
        "lat_p50": _pct(lat, 0.5), "lat_p99": _pct(lat, 0.99), "lat_max": max(lat) if lat else float("nan"),
        "cpu_pct": cpu, "wall_s": wall,
    }


def main(argv: list[str]) -> None:
    """Run both sessions and print the table side by side."""
    seconds = 60.0
    for i, a in enumerate(argv):
        if a.startswith("--seconds"):
            seconds = float(a.split("=", 1)[1]) if "=" in a else float(argv[i + 1])
    print(f"30 Hz setpoint stream over UDP loopback, {seconds:g} s per session, "
          f"host pid {os.getpid()}, vehicle in its own process")
    runs = [_session(p, seconds) for p in ("kickflight", "pack-after", "sleep-only", "sleep")]
    rows = [
        ("setpoints sent / arrived", "sent", "received", "{:.0f}"),
        ("send call lateness p50 [ms]", "woke_p50", None, "{:.3f}"),
        ("send call lateness p99 [ms]", "woke_p99", None, "{:.3f}"),
        ("send call lateness max [ms]", "woke_max", None, "{:.3f}"),
        ("send duration p50 [ms]", "call_p50", None, "{:.3f}"),
        ("send duration p99 [ms]", "call_p99", None, "{:.3f}"),
        ("datagram out, late p50 [ms]", "late_p50", None, "{:.3f}"),
        ("datagram out, late p99 [ms]", "late_p99", None, "{:.3f}"),
        ("datagram out, late max [ms]", "late_max", None, "{:.3f}"),
        ("period error p50 [ms]", "period_p50", None, "{:.3f}"),
        ("period error p99 [ms]", "period_p99", None, "{:.3f}"),
        ("period error max [ms]", "period_max", None, "{:.3f}"),
        ("deadline->vehicle p50 [ms]", "arr_p50", None, "{:.3f}"),
        ("deadline->vehicle p99 [ms]", "arr_p99", None, "{:.3f}"),
        ("send->vehicle latency p50 [ms]", "lat_p50", None, "{:.3f}"),
        ("send->vehicle latency p99 [ms]", "lat_p99", None, "{:.3f}"),
        ("send->vehicle latency max [ms]", "lat_max", None, "{:.3f}"),
        ("host CPU [% of a core]", "cpu_pct", None, "{:.2f}"),
    ]
    print(f"{'figure':<32} {'kickflight':>12} {'pack after':>12} {'sleep only':>12} {'sleep loop':>12}")
    for label, key, key2, fmt in rows:
        cells = [f"{r[key]:.0f}/{r[key2]:.0f}" if key2 else fmt.format(r[key]) for r in runs]
        print(f"{label:<32} " + " ".join(f"{c:>12}" for c in cells))
    ours = runs[0]
    bench.target("fly setpoint lateness p99, sleep then spin [ms]", ours["late_p99"], 0.2, higher_is_better=False)
    bench.target("fly send->vehicle latency p99 [ms]", ours["lat_p99"], 2.0, higher_is_better=False)
    print(f"targets: lateness p99 < 0.2 ms ({'met' if ours['late_p99'] < 0.2 else 'NOT met'}: "
          f"{ours['late_p99']:.3f} ms, of which the send itself {ours['call_p50']:.3f} ms p50; it "
          f"starts {ours['woke_p99']:.3f} ms p99 after its deadline), latency p99 < 2 ms; the spin costs "
          f"{ours['cpu_pct'] - runs[2]['cpu_pct']:.2f} % of a core over sleeping only")
    print(f"(machine load average {os.getloadavg()[0]:.2f}: a loaded host delays wake-ups and spins alike)")
