"""Soak the Crazyflie path: `hil fly` sessions in a row on one emulated Crazyflie and one gateway, stopped 5 ways.

    python -m bench soak [--sessions=N] [--keep=DIR]   (N default 20, real time, ~40-70 s a session;
                                                   DIR: keep the fly runs and the logs)

One CRTP face (`hil emulate --face crtp`'s server) runs in a thread of this process, so its vehicle is
watched from inside: after every commander tick the truth is read for touchdowns and the supervisor
for its state. One `hil gateway` stands in front of it for the whole soak (restarted only after the
stop that is its own SIGTERM), and each session is `hil fly S2-T4 --vehicle udpin:127.0.0.1:14540+N`.
The stops, in turn: normal (the trial ends), Ctrl-C (SIGINT) of fly, SIGTERM of fly, SIGTERM of the
gateway, link stall (fly frozen with SIGSTOP: no setpoints reach the gateway, whose offboard-loss
failsafe lands the vehicle; SIGCONT once it is down). A mid-flight stop comes 5 s after the vehicle
first passed 0.8 m.

Per session: armed (the supervisor reached Flying), every touchdown's speed (the truth's largest
downward speed within the last 5 cm above the floor; 0.5 m/s or more is a fall), locked (the
supervisor Locked at any time in the session or while it settles after it), fly's exit code.
Targets: 0 falls, 0 locked supervisors, every session armed.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from bench import target
from firmware_model.crtp.server import CrtpConfig, CrtpServer
from firmware_model.crtp.supervisor import FLYING, LEVEL_OUT, LOCKED
from firmware_model.wire.ports import ports
from firmware_model.wire.ready import GATEWAY_READY
from hil.fly.children import Child, gateway_argv, hil_argv

TRIAL = "S2-T4"
STOPS = ("normal", "ctrl-c of fly", "sigterm of fly", "sigterm of gateway", "link stall")
FALL_MPS = 0.5  # touchdown at this vertical speed or more is a fall (issue 21)
APPROACH_M = 0.05  # m above the floor: the touchdown speed is the largest downward speed below this
CONTACT_M = 0.002  # m: on the floor
HIGH_M = 0.8  # m: airborne for the mid-flight stops, which come STOP_AFTER_S later
STOP_AFTER_S = 5.0
SETTLE_S = 3.0  # s after a session for the supervisor to show a lock (watchdog 2 s) or go back to ready
SESSION_TIMEOUT_S = 240.0
INSTANCE = 24  # emulator CRTP 19850+24, gateway MAVLink 14540+24 (bench_crtp holds 26 and 27)


@dataclass
class Session:
    """What one session did (touchdown speeds in m/s, truth)."""

    stop: str
    armed: bool = False
    locked: bool = False
    touchdowns: list[float] = field(default_factory=list)
    fly_rc: int | None = None
    stopped: bool = True  # False: a mid-flight stop never came (fly ended before the vehicle flew)

    @property
    def fall(self) -> bool:
        return any(v >= FALL_MPS for v in self.touchdowns)


class Watch:
    """Reads the emulated vehicle after every commander tick (in the server's thread)."""

    def __init__(self, server: CrtpServer) -> None:
        self.v = server.vehicle
        self.ground = self.v.sim.params.ground_z
        self.session = Session("")
        self.high_since: float | None = None
        self._air = False
        self._approach = 0.0
        tick = self.v.tick

        def watched_tick():
            out = tick()
            self._observe()
            return out

        self.v.tick = watched_tick  # the server looks tick up on its vehicle at every call

    def begin(self, stop: str) -> Session:
        self.high_since = None
        self.session = Session(stop)
        return self.session

    def _observe(self) -> None:
        st, sup, s = self.v.sim.state(), self.v.supervisor, self.session
        z = st.pos[2] - self.ground
        if z > APPROACH_M:
            self._air, self._approach = True, 0.0
        elif self._air:
            self._approach = max(self._approach, -st.vel[2])
            if z < CONTACT_M:
                s.touchdowns.append(round(self._approach, 3))
                self._air = False
        if z > HIGH_M and self.high_since is None:
            self.high_since = time.monotonic()
        s.armed |= sup.state in (FLYING, LEVEL_OUT)
        s.locked |= sup.state == LOCKED

    @property
    def down(self) -> bool:
        return not self._air and not self.v.sim.armed and self.v.supervisor.state not in (FLYING, LEVEL_OUT)


def _serve(server: CrtpServer, stop: threading.Event) -> threading.Thread:
    th = threading.Thread(target=lambda: server.run(stop.is_set), name="crtp-face", daemon=True)
    th.start()
    return th


def _gateway(n: int, tmp: Path, k: int) -> Child:
    argv = gateway_argv(crazyflie=ports(n).crtp_uri, instance=n, extra=["--cache", str(tmp / "cache")])
    gw = Child("hil gateway", argv, tmp / f"gateway-{k}.log", GATEWAY_READY)
    gw.wait_ready(60.0)
    return gw


def _wait(cond, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def _stop_mid_flight(stop: str, fly: subprocess.Popen, gw: Child, watch: Watch) -> bool:
    """Apply ``stop`` once the vehicle has flown STOP_AFTER_S above HIGH_M; return False if fly ended first."""
    if not _wait(lambda: watch.high_since is not None and time.monotonic() - watch.high_since > STOP_AFTER_S
                 or fly.poll() is not None, 120.0) or fly.poll() is not None:
        return False  # never flew, or ended first: the row says so
    if stop == "ctrl-c of fly":
        fly.send_signal(signal.SIGINT)
    elif stop == "sigterm of fly":
        fly.send_signal(signal.SIGTERM)
    elif stop == "sigterm of gateway":
        gw.proc.send_signal(signal.SIGTERM)
    elif stop == "link stall":
        fly.send_signal(signal.SIGSTOP)
        try:
            _wait(lambda: watch.down, 30.0)
        finally:
            fly.send_signal(signal.SIGCONT)
    return True


def _session(k: int, stop: str, n: int, tmp: Path, gw: Child, watch: Watch) -> tuple[Session, Child]:
    s = watch.begin(stop)
    log = open(tmp / f"fly-{k}.log", "w")
    fly = subprocess.Popen(hil_argv("fly", TRIAL, "--vehicle", f"udpin:127.0.0.1:{ports(n).api_target}",
                                    "--out", str(tmp / f"run-{k}")), stdout=log, stderr=subprocess.STDOUT)
    applied = False
    try:
        if stop != "normal":
            applied = s.stopped = _stop_mid_flight(stop, fly, gw, watch)
        s.fly_rc = fly.wait(SESSION_TIMEOUT_S)
    finally:
        if fly.poll() is None:
            fly.kill()
            fly.wait()
        log.close()
    if stop == "sigterm of gateway":
        if applied:
            gw.proc.wait(60.0)  # it lands first; a second SIGTERM (gw.stop) would cut the motors
        gw.stop()
        gw = _gateway(n, tmp, k + 1)
    _wait(lambda: watch.down, 30.0)
    time.sleep(SETTLE_S)
    watch.session = Session("")  # nothing after this counts for the session
    return s, gw


def _free(n: int) -> bool:
    p = ports(n)
    for port in (p.crtp, p.api_target, p.api_local, p.gcs_local):
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
        finally:
            probe.close()
    return True


def _table(rows: list[Session]) -> None:
    print("(stop): fly ended before the stop could be made")
    print(f"{'#':>3} {'stop':<20} {'armed':>5} {'locked':>6} {'fall':>4} {'fly rc':>6}  touchdown m/s")
    for k, s in enumerate(rows, 1):
        stop = s.stop if s.stopped else f"({s.stop})"
        print(f"{k:>3} {stop:<20} {'yes' if s.armed else 'NO':>5} {'YES' if s.locked else 'no':>6} "
              f"{'YES' if s.fall else 'no':>4} {s.fly_rc!s:>6}  {', '.join(f'{v:.2f}' for v in s.touchdowns) or '-'}")


def main(argv: list[str]) -> int:
    """Run the soak; print the table and record the targets."""
    p = argparse.ArgumentParser(prog="python -m bench soak")
    p.add_argument("--sessions", type=int, default=20)
    p.add_argument("--keep", default=None)
    args, _ = p.parse_known_args(argv)
    n = INSTANCE
    if not _free(n):
        sys.stderr.write(f"error: instance {n}'s ports are taken\n")
        return 2
    rows: list[Session] = []
    server = CrtpServer(CrtpConfig(instance=n))
    watch = Watch(server)
    stop = threading.Event()
    th = _serve(server, stop)
    with tempfile.TemporaryDirectory(prefix="kickflight-soak-") as tmp_name:
        tmp = Path(tmp_name)
        gw = _gateway(n, tmp, 0)
        try:
            for k in range(args.sessions):
                s, gw = _session(k, STOPS[k % len(STOPS)], n, tmp, gw, watch)
                rows.append(s)
                print(f"session {k + 1}: {s.stop}: armed {s.armed}, locked {s.locked}, touchdowns {s.touchdowns}, "
                      f"fly exit {s.fly_rc}", flush=True)
        finally:
            gw.stop()
            stop.set()
            th.join(10)
            server.close()
            if args.keep:
                shutil.copytree(tmp, args.keep, dirs_exist_ok=True)
    _table(rows)
    falls = sum(s.fall for s in rows)
    target(f"soak: falls in {len(rows)} sessions", falls, 0, higher_is_better=False)
    target(f"soak: locked supervisors in {len(rows)} sessions", sum(s.locked for s in rows), 0, higher_is_better=False)
    target(f"soak: sessions that armed, of {len(rows)}", sum(s.armed for s in rows), len(rows), higher_is_better=True)
    return 0
