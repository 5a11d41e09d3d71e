"""The one launcher of child processes (emulator, mocap bridge, gateway) and owner of their command lines.

``emulator_argv``, ``bridge_argv`` and ``gateway_argv`` are the only places that
spell a child's command line (`hil fly`, ``hil.testing``, tests and benchmarks
use them); ``fly_children`` lists what `hil fly` starts for its target. `hil fly`
runs each with ``Child``; ``spawn_bridge`` starts a `hil bridge` on its own and
returns once it is ready, raising the error it printed if it exits first.

A child is started in its own session (so a Ctrl-C at the terminal reaches
`hil fly`, which lands the vehicle, and not the emulator flying it), with
the kernel told to SIGTERM it if `hil fly` dies (``PR_SET_PDEATHSIG``, so a
kill -9 of the host leaves no orphan). Its stdout is read by a thread: the
ready line is awaited, everything else is kept in a log file with stderr.
`stop` sends SIGTERM, waits, then SIGKILL.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import BRIDGE_READY, EMULATE_READY, GATEWAY_READY
from firmware_model.wire.vehicle_url import VehicleKind
from trajectories.errors import FlightAborted, InputError

PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_GRACE_S = 3.0  # s between SIGTERM and SIGKILL
EXIT_BAD_INPUT = 2  # a child's exit code for a bad option (docs/CONTRACT.md)


def _death_signal_setter():
    """Return a preexec function that asks the kernel to SIGTERM the child when we die, or None (not Linux).

    libc is resolved here, in the parent: between fork and exec (other threads
    running) the child then only calls one C function, no loading, no imports.
    """
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None  # not Linux: the try/finally in `hil fly` still stops the child on every normal path

    def setter() -> None:
        prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))

    return setter


class Child:
    """One child process whose stdout/stderr go to ``log_path``; ``ready`` is set on a line starting with
    ``ready_prefix``."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path, ready_prefix: str | None) -> None:
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        self.ready_prefix = ready_prefix
        self.ready_line: str | None = None
        self.ready = threading.Event()
        self._log = open(log_path, "a", encoding="utf-8")
        self._log.write(f"$ {' '.join(self.argv)}\n")
        self._log.flush()
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._log, text=True, bufsize=1, env=env,
                                     start_new_session=True, preexec_fn=_death_signal_setter())
        self._reader = threading.Thread(target=self._read, name=f"{name}-stdout", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        """The child's process id."""
        return self.proc.pid

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if self.ready_prefix is not None and not self.ready.is_set() and line.startswith(self.ready_prefix):
                self.ready_line = line.strip()
                self.ready.set()
            try:
                self._log.write(line)
                self._log.flush()
            except (ValueError, OSError):  # log closed by stop(), or the disk is full: drain, never block the child
                pass

    def wait_ready(self, timeout_s: float, interrupted=lambda: False) -> str:
        """Return the ready line; FlightAborted if the child exits or stays silent for ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while not self.ready.wait(0.05):
            if interrupted():
                raise FlightAborted(f"interrupted while waiting for {self.name} to start")
            code = self.proc.poll()
            if code is not None:
                raise FlightAborted(f"{self.name} exited with code {code} before it was ready: {self.last_error()}")
            if time.monotonic() > end:
                raise FlightAborted(f"{self.name} did not print its ready line within {timeout_s:g} s "
                                    f"(see {self.log_path})")
        return self.ready_line or ""

    def exited(self) -> int | None:
        """Return the exit code if the child has exited, else None."""
        return self.proc.poll()

    def last_error(self) -> str:
        """Return the last `error:` line (or last line) the child logged, for an error message."""
        try:
            lines = [ln.strip() for ln in self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
                     if ln.strip() and not ln.startswith("$ ")]
        except OSError:
            return "(no log)"
        errors = [ln for ln in lines if ln.startswith("error:")]
        return (errors or lines or ["(no output)"])[-1]

    def stop(self) -> int | None:
        """Stop the child (SIGTERM, then SIGKILL after STOP_GRACE_S); return its exit code."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(signal.SIGTERM)
                self.proc.wait(timeout=STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=STOP_GRACE_S)
            except ProcessLookupError:
                pass
        self._reader.join(timeout=1.0)
        try:
            self._log.close()
        except OSError:
            pass
        return self.proc.returncode


def hil_argv(*args: str) -> list[str]:
    """Return the argv that runs ``python -m hil ARGS`` with this interpreter."""
    return [sys.executable, "-m", "hil", *args]


def _flags(pairs: Sequence[tuple[str, object]]) -> list[str]:
    """Return ``--flag value`` for each pair whose value is not None (None: the child's own default applies)."""
    out: list[str] = []
    for flag, value in pairs:
        if value is not None:
            out += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return out


def emulator_argv(*, instance: int = 0, face: str | None = None, controller: str | None = None,
                  speed: float | None = None, mocap: str | None = None, profile: str | None = None,
                  signing_key: str | None = None, zenoh_config: str | None = None, gains: str | None = None,
                  lockstep: bool = False, extra: Sequence[str] = ()) -> list[str]:
    """Return the argv that runs ``hil emulate`` with these options (``extra``: more of its flags)."""
    return hil_argv("emulate", *_flags((("--face", face), ("--instance", instance), ("--controller", controller),
                                        ("--speed", speed), ("--mocap", mocap), ("--profile", profile),
                                        ("--signing-key", signing_key), ("--zenoh-config", zenoh_config),
                                        ("--gains", gains))), *(["--lockstep"] if lockstep else []), *extra)


def gateway_argv(*, crazyflie: str, instance: int = 0, mocap: str | None = None, profile: str | None = None,
                 signing_key: str | None = None, extra: Sequence[str] = ()) -> list[str]:
    """Return the argv that runs ``hil gateway`` to the Crazyflie at cflib URI ``crazyflie``."""
    return hil_argv("gateway", *_flags((("--crazyflie", crazyflie), ("--instance", instance), ("--mocap", mocap),
                                        ("--profile", profile), ("--signing-key", signing_key))), *extra)


def bridge_argv(*, instance: int = 0, body: str | None = None, vehicle: str | None = None,
                zenoh_config: str | None = None, source: str = "zenoh", system: str | None = None,
                host: str | None = None, speed: float = 1.0, message: str = "odometry",
                lost_after_s: float | None = None, signing_key: str | None = None,
                extra: Sequence[str] = ()) -> list[str]:
    """Return the argv that runs ``hil bridge`` with these options (also usable by hand or from another tool)."""
    return hil_argv("bridge", *_flags((("--instance", instance), ("--source", source), ("--message", message),
                                       ("--speed", float(speed)), ("--body", body), ("--vehicle", vehicle),
                                       ("--zenoh-config", zenoh_config), ("--system", system), ("--host", host),
                                       ("--lost-after", lost_after_s), ("--signing-key", signing_key))), *extra)


class BridgeProcess(Child):
    """A running ``hil bridge`` started by ``spawn_bridge``; its output is kept for ``stderr_text``."""

    def __init__(self, argv: Sequence[str], log_dir: tempfile.TemporaryDirectory) -> None:
        self._dir = log_dir
        self._text: str | None = None
        super().__init__("hil bridge", argv, Path(log_dir.name) / "bridge.log", BRIDGE_READY)

    @property
    def stderr_text(self) -> str:
        """Return what the child printed (stderr, and stdout after the ready line)."""
        if self._text is not None:
            return self._text
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def stop(self) -> int | None:
        """Stop the child (as ``Child.stop``), keep its output in memory, remove the log."""
        code = super().stop()
        if self._text is None:
            self._text = self.stderr_text
            self._dir.cleanup()
        return code


def spawn_bridge(*, ready_timeout: float = 20.0, **options) -> BridgeProcess:
    """Start ``hil bridge`` (options as ``bridge_argv``) and return it once it printed its ready line.

    Raises
    ------
    InputError (the child exited with code 2) / FlightAborted (any other exit, or not ready within
    ``ready_timeout`` s): the message is the child's ``error:`` line.
    """
    proc = BridgeProcess(bridge_argv(**options), tempfile.TemporaryDirectory(prefix="kickflight-bridge-"))
    try:
        proc.wait_ready(ready_timeout)
    except FlightAborted:
        code = proc.exited()
        last = proc.last_error()
        proc.stop()
        if code is None:
            raise FlightAborted(f"hil bridge: not ready after {ready_timeout:.0f} s") from None
        text = last[len("error: "):] if last.startswith("error: ") else f"hil bridge exited with code {code}"
        raise (InputError if code == EXIT_BAD_INPUT else FlightAborted)(text) from None
    return proc


@dataclass(frozen=True)
class ChildCommand:
    """How `hil fly` starts one child: what to call it, its command line, its log file and ready line."""

    name: str  # for messages: "the emulated vehicle"
    argv: list[str]
    log_name: str  # file name in the run directory
    ready: str  # the prefix of the line the child prints once it serves (firmware_model.wire.ready)


def fly_children(opts: Any, emulator_zenoh_config: str | None) -> list[ChildCommand]:
    """Return each vehicle-side child of `hil fly`, in start order.

    ``opts`` is a ``hil.fly.flight.FlyOptions`` of an emulated or crazyflie target: the PX4-like
    emulator; or for crazyflie:emulated the CRTP emulator, then the gateway; for a real crazyflie: the
    gateway. The mocap bridge (``bridge_argv``) is started after them, with the session's zenoh config.
    """
    target = opts.target
    if target.kind not in (VehicleKind.CRAZYFLIE, VehicleKind.CRAZYFLIE_EMULATED):
        # in lockstep: a host the machine starves slows its own emulated vehicle instead of flying it late
        # (firmware_model.px4.lockstep); the waits are counted in emulator.log
        argv = emulator_argv(instance=opts.instance, controller=opts.controller, speed=float(opts.speed),
                             mocap=opts.mocap, profile=opts.profile, signing_key=opts.signing_key,
                             zenoh_config=emulator_zenoh_config, lockstep=True)
        return [ChildCommand("the emulated vehicle", argv, "emulator.log", EMULATE_READY)]
    out = []
    uri = target.url
    if target.kind is VehicleKind.CRAZYFLIE_EMULATED:
        argv = emulator_argv(face="crtp", instance=opts.instance, controller=opts.controller, mocap=opts.mocap,
                             profile=opts.profile, zenoh_config=emulator_zenoh_config)
        out.append(ChildCommand("the emulated Crazyflie (CRTP)", argv, "emulator.log", EMULATE_READY))
        uri = ports(opts.instance).crtp_uri
    argv = gateway_argv(crazyflie=uri, instance=opts.instance, mocap=opts.mocap, profile=opts.profile,
                        signing_key=opts.signing_key)
    out.append(ChildCommand("the Crazyflie gateway", argv, "gateway.log", GATEWAY_READY))
    return out
