"""Test support for the emulated vehicle: start `hil emulate` as a subprocess, talk to it with pymavlink, stop it.

Instance numbers come from the ``instance`` / ``module_instance`` fixtures (tests/instances.py), never
hand-picked. Every test that starts an emulator stops it (SIGTERM, then kill), in a ``finally`` or a fixture.
"""

from __future__ import annotations

import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.ready import EMULATE_READY  # noqa: E402
from hil.fly.children import emulator_argv  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
READY_TIMEOUT_S = 60.0  # a cold numba cache compiles the kernel first
# A test that waits without reading (sleep, a takeoff watched by time) must not lose what comes next: the
# default 212 KB receive buffer holds 256 datagrams, 1.6 s of the API link's 163 datagrams/s (one message
# per datagram, as PX4's send_finish), and the kernel drops the COMMAND_ACK that lands in a full buffer.
RCVBUF_BYTES = 8 << 20  # capped by net.core.rmem_max: 4 MB there, ~30 s of the stream


@dataclass
class Emulator:
    """A running `hil emulate` child."""

    instance: int
    speed: float
    proc: subprocess.Popen
    ready: str
    stderr: str = ""
    returncode: int | None = None
    extra: list[str] = field(default_factory=list)

    @property
    def sysid(self) -> int:
        return 1 + self.instance

    @property
    def api_port(self) -> int:
        return ports(self.instance).api_target

    @property
    def vehicle_port(self) -> int:
        return ports(self.instance).api_local

    def stop(self, sig: int = signal.SIGTERM) -> int:
        """Stop the child with ``sig`` (then kill after 10 s); return its exit code and keep its stderr."""
        if self.returncode is None:
            if self.proc.poll() is None:
                self.proc.send_signal(sig)
            try:
                _, err = self.proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                _, err = self.proc.communicate()
            self.stderr = err or ""
            self.returncode = self.proc.returncode
        return self.returncode


def start_emulator(instance: int, *args: str, speed: float = 1.0) -> Emulator:
    """Start `python -m hil emulate --instance N --speed S ARGS` and return once it printed its ready line."""
    cmd = emulator_argv(instance=instance, speed=float(speed), extra=args)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + READY_TIMEOUT_S
    line = ""
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            line = proc.stdout.readline()
            if line.startswith(EMULATE_READY):
                return Emulator(instance, speed, proc, line.strip(), extra=list(args))
            if not line:
                break
    proc.kill()
    _, err = proc.communicate()
    raise AssertionError(f"emulator did not get ready: {line!r} {err}")


def connect(emu: Emulator, port: int | None = None, source_system: int = 245):
    """Return a pymavlink connection listening where the vehicle's API link sends, after its first heartbeat."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port or emu.api_port}", source_system=source_system,
                                      source_component=190, dialect="common")
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None, "no heartbeat from the emulator"
    conn.target_system = emu.sysid
    conn.target_component = 1
    return conn


def command(conn, cmd: int, *params: float, timeout: float = 3.0, target_system: int | None = None) -> int | None:
    """Send COMMAND_LONG ``cmd`` with ``params`` (padded to 7) and return the ACK's result, or None if none came."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system if target_system is None else target_system, 1, cmd, 0, *p)
    return wait_ack(conn, cmd, timeout)


def command_with_retries(conn, cmd: int, *params: float, tries: int = 4, timeout: float = 0.5) -> int | None:
    """Send a command as MAVSDK does: retry after ``timeout`` s, confirmation counting up; return the result."""
    p = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(tries):
        conn.mav.command_long_send(conn.target_system, 1, cmd, confirmation, *p)
        result = wait_ack(conn, cmd, timeout)
        if result is not None:
            return result
    return None


def wait_ack(conn, cmd: int, timeout: float = 3.0) -> int | None:
    """Return the result of the next COMMAND_ACK for ``cmd`` within ``timeout`` s, or None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if m is not None and m.command == cmd and m.get_srcSystem() == conn.target_system:
            return m.result
    return None


def wait_for(conn, predicate, msg_type: str, timeout: float):
    """Return the first ``msg_type`` message satisfying ``predicate`` within ``timeout`` s, or None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=msg_type, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if m is not None and m.get_srcSystem() == conn.target_system and predicate(m):
            return m
    return None


def set_mode(conn, mode) -> int | None:
    """Request a px4.Px4Mode with MAV_CMD_DO_SET_MODE once; return the ACK result (None: no ACK in 3 s)."""
    main, sub = mode.value
    return command(conn, mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                   int(main), int(sub))


def send_setpoint(conn, n: float, e: float, d: float, type_mask: int = 2552, frame: int = 1, yaw: float = 0.0,
                  boot_ms: int = 0, target_system: int | None = None) -> None:
    """Send one SET_POSITION_TARGET_LOCAL_NED (position only by default)."""
    conn.mav.set_position_target_local_ned_send(boot_ms, conn.target_system if target_system is None else target_system,
                                                1, frame, type_mask, n, e, d, 0, 0, 0, 0, 0, 0, yaw, 0)


def run_example_sped_up(emu: "Emulator", example: str, timeout_s: float = 90.0) -> subprocess.CompletedProcess:
    """Run examples/``example`` unmodified against ``emu``: only its address is given, and its
    asyncio.sleep waits are divided by the emulator's --speed (a wrapper, not an edit)."""
    wrapper = (f"import asyncio, runpy, sys; _sleep = asyncio.sleep; "
               f"asyncio.sleep = lambda d, *a, **k: _sleep(d / {emu.speed}, *a, **k); "
               f"sys.argv = sys.argv[1:]; runpy.run_path(sys.argv[0], run_name='__main__')")
    script = os.path.join(ROOT, "examples", example)
    return subprocess.run([sys.executable, "-c", wrapper, script, f"udpin://0.0.0.0:{emu.api_port}"],
                          capture_output=True, text=True, timeout=timeout_s)
