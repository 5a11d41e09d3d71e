"""Benchmark `hil emulate`: loop timing at --speed 1, the fastest --speed that still holds the rates, CPU and memory.

For each speed an emulator runs as its own process (instance 29) with a
pymavlink client that arms it, takes off and then reads everything it sends
while streaming a position setpoint in OFFBOARD (50 Hz of vehicle time). Figures:

- late p50/p99/max: how late the loop woke against its absolute deadline
  (the emulator's own measurement, printed on its stop line);
- behind max: how far vehicle time ever trailed wall time x speed;
- x real: vehicle seconds per wall second achieved; "holds" means x real
  within 1 % of the speed, no schedule slip, and behind max < 20 ms;
- LPOS Hz: LOCAL_POSITION_NED received per second of vehicle time (50 wanted);
- CPU % of one core and resident memory of the emulator process (RSS, and its anonymous
  part: the rest is shared-library text, mostly numba's LLVM, shared by every emulator).

Ratios are against the first run (--speed 1, the baseline). ``--quick`` runs 3 s per speed;
``--speeds=1,50,100`` picks the speeds.
"""

from __future__ import annotations

import os
import signal
import sys
import time

os.environ.setdefault("MAVLINK20", "1")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
INSTANCE = 29
SPEEDS = (1, 5, 10, 20, 50, 100, 200)


def _proc_stats(pid: int) -> tuple[float, float, float]:
    """Return (cpu seconds user+system, resident MB, anonymous resident MB) of ``pid`` from /proc."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu = (int(fields[11]) + int(fields[12])) / ticks
    rss = anon = 0.0
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1]) / 1024.0
            elif line.startswith("RssAnon:"):
                anon = int(line.split()[1]) / 1024.0
    return cpu, rss, anon


def _parse_stop(line: str) -> dict[str, float]:
    def after(key: str) -> float:
        return float(line.split(key, 1)[1].split()[0].rstrip("%;"))
    return {"p50": after("late p50 "), "p99": after(" p99 "), "max": after(" max "), "behind": after("behind max "),
            "slips": after("slips "), "busy": after("busy ")}


def run_speed(speed: float, seconds: float) -> dict[str, float]:
    """Fly one emulator at ``speed`` for ``seconds`` of wall time; return its figures."""
    from pymavlink import mavutil

    sys.path.insert(0, os.path.join(ROOT, "tests"))
    from emulate_harness import command, connect, send_setpoint, set_mode, start_emulator

    from firmware_model.wire.px4 import Px4Mode

    M = mavutil.mavlink
    emu = start_emulator(INSTANCE, speed=speed)
    try:
        conn = connect(emu)
        command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        command(conn, M.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7)
        time.sleep(4.0 / speed + 0.2)
        send_setpoint(conn, 0.0, 0.0, -1.0)
        set_mode(conn, Px4Mode.OFFBOARD)
        cpu0, _, _ = _proc_stats(emu.proc.pid)
        w0 = time.monotonic()
        first = last = None
        n = 0
        next_sp = w0
        while time.monotonic() - w0 < seconds:
            now = time.monotonic()
            if now >= next_sp:
                send_setpoint(conn, 0.0, 0.0, -1.0)
                next_sp += 0.02 / speed
            m = conn.recv_match(blocking=True, timeout=0.01)
            if m is not None and m.get_type() == "LOCAL_POSITION_NED":
                first = m.time_boot_ms if first is None else first
                last = m.time_boot_ms
                n += 1
        wall = time.monotonic() - w0
        cpu1, rss, anon = _proc_stats(emu.proc.pid)
        conn.close()
    finally:
        emu.stop(signal.SIGTERM)
    stop = [ln for ln in emu.stderr.splitlines() if ln.startswith("emulate: stopped")][-1]
    fig = _parse_stop(stop)
    vehicle_s = (last - first) / 1000.0 if first is not None and last is not None and last > first else 0.0
    fig.update(speed=speed, xreal=vehicle_s / wall, lpos_hz=(n - 1) / vehicle_s if vehicle_s > 0 else 0.0,
               cpu=100.0 * (cpu1 - cpu0) / wall, rss=rss, anon=anon)
    fig["holds"] = float(abs(fig["xreal"] / speed - 1.0) < 0.01 and fig["slips"] == 0 and fig["behind"] < 20.0)
    return fig


def main(argv: list[str]) -> None:
    """Print the emulator timing table (``--quick``: 3 s per speed, else 10 s at x1 and 5 s at the others)."""
    quick = "--quick" in argv
    speeds = SPEEDS
    for a in argv:
        if a.startswith("--speeds="):
            speeds = tuple(float(v) for v in a.split("=", 1)[1].split(","))
    rows = [run_speed(s, 3.0 if quick else (10.0 if s == 1 else 5.0)) for s in speeds]
    base = rows[0]
    print(f"hil emulate timing (instance {INSTANCE}, pymavlink client streaming setpoints in OFFBOARD; "
          f"{os.cpu_count()} cores shared, figures are noisy)")
    print(f"{'speed':>6} {'x real':>7} {'late p50':>9} {'p99':>7} {'max':>7} {'behind':>7} {'slips':>5} "
          f"{'LPOS Hz':>7} {'CPU %':>6} {'CPU/x1':>6} {'RSS MB':>7} {'anon MB':>7} holds")
    for r in rows:
        print(f"{r['speed']:>6g} {r['xreal']:>7.2f} {r['p50']:>7.3f}ms {r['p99']:>5.2f}ms {r['max']:>5.1f}ms "
              f"{r['behind']:>5.1f}ms {int(r['slips']):>5} {r['lpos_hz']:>7.1f} {r['cpu']:>6.1f} "
              f"{r['cpu'] / max(base['cpu'], 1e-9):>6.2f} {r['rss']:>7.1f} {r['anon']:>7.1f} {'yes' if r['holds'] else 'NO'}")
    held = [r["speed"] for r in rows if r["holds"]]
    print(f"fastest --speed holding its rates: {max(held):g}" if held else "no speed held its rates")


if __name__ == "__main__":
    main(sys.argv[1:])
