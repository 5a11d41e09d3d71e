"""Child processes of `hil fly`: the emulated vehicle and the mocap bridge, started and always stopped.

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
import threading
import time
from pathlib import Path
from typing import Sequence

from trajectories.errors import FlightAborted

PR_SET_PDEATHSIG = 1  # linux/prctl.h
STOP_GRACE_S = 3.0  # s between SIGTERM and SIGKILL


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
    """One child process whose stdout/stderr go to ``log_path``; ``ready`` is set on a line starting with ``ready_prefix``."""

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
