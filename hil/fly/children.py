"""The one launcher of child processes (the emulated vehicle, the mocap bridge): started, awaited, always stopped.

`hil fly` starts its children with ``Child``; ``spawn_bridge`` starts a
`hil bridge` on its own (tests, benchmarks, other tools) and returns once it
is ready, raising the error it printed if it exits first.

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
from pathlib import Path
from typing import Any, Sequence

from firmware_model.wire.ports import ports
from firmware_model.wire.vehicle_url import VehicleKind
from trajectories.errors import FlightAborted, InputError

PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_GRACE_S = 3.0  # s between SIGTERM and SIGKILL
BRIDGE_READY_PREFIX = "bridge: ready"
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
            except ValueError:  # log closed by stop(): drain silently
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


def bridge_argv(*, instance: int = 0, body: str | None = None, vehicle: str | None = None,
                zenoh_config: str | None = None, source: str = "zenoh", system: str | None = None,
                host: str | None = None, speed: float = 1.0, message: str = "odometry",
                lost_after_s: float | None = None, signing_key: str | None = None,
                extra: Sequence[str] = ()) -> list[str]:
    """Return the argv that runs ``hil bridge`` with these options (also usable by hand or from another tool)."""
    args = ["bridge", "--instance", str(instance), "--source", source, "--message", message, "--speed", f"{speed:g}"]
    for flag, value in (("--body", body), ("--vehicle", vehicle), ("--zenoh-config", zenoh_config),
                        ("--system", system), ("--host", host),
                        ("--lost-after", None if lost_after_s is None else f"{lost_after_s:g}"),
                        ("--signing-key", signing_key)):
        if value is not None:
            args += [flag, value]
    return hil_argv(*args, *extra)


class BridgeProcess(Child):
    """A running ``hil bridge`` started by ``spawn_bridge``; its output is kept for ``stderr_text``."""

    def __init__(self, argv: Sequence[str], log_dir: tempfile.TemporaryDirectory) -> None:
        self._dir = log_dir
        self._text: str | None = None
        super().__init__("hil bridge", argv, Path(log_dir.name) / "bridge.log", BRIDGE_READY_PREFIX)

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


# -- The children `hil fly --vehicle crazyflie:...` starts: the gateway, and for crazyflie:emulated the CRTP emulator
# first.
GATEWAY_READY_PREFIX = "gateway: ready"
EMULATOR_READY_PREFIX = "emulate: ready"


def children_argv(opts: Any, emulator_zenoh_config: str | None) -> list[tuple[str, list[str], str, str]]:
    """Return (name, argv, log file name, ready prefix) of each child, in start order, for a crazyflie target."""

    target = opts.target
    out = []
    uri = target.url
    if target.kind is VehicleKind.CRAZYFLIE_EMULATED:
        argv = hil_argv("emulate", "--face", "crtp", "--instance", str(opts.instance), "--controller", opts.controller,
                        "--mocap", opts.mocap)
        if opts.profile:
            argv += ["--profile", opts.profile]
        if emulator_zenoh_config:
            argv += ["--zenoh-config", emulator_zenoh_config]
        out.append(("the emulated Crazyflie (CRTP)", argv, "emulator.log", EMULATOR_READY_PREFIX))
        uri = ports(opts.instance).crtp_uri
    argv = hil_argv("gateway", "--crazyflie", uri, "--instance", str(opts.instance), "--mocap", opts.mocap)
    if opts.profile:
        argv += ["--profile", opts.profile]
    if opts.signing_key:
        argv += ["--signing-key", opts.signing_key]
    out.append(("the Crazyflie gateway", argv, "gateway.log", GATEWAY_READY_PREFIX))
    return out
