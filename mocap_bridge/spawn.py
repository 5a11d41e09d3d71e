"""Start ``hil bridge`` as a child process and wait for its ready line: what ``hil fly --mocap zenoh`` uses.

    proc = spawn_bridge(instance=N, zenoh_config=FILE, speed=S)   # returns once "bridge: ready ..." is printed
    ...                                                            # fly; kickflight/cf<1+N>/state is live
    rc = proc.stop()                                               # SIGTERM, then wait; 0 on a clean stop

The command line it runs (also usable by hand or from another tool):

    python -m hil bridge --instance N [--zenoh-config FILE] [--speed S] [--body NAME] [--vehicle URL] ...

A child that exits before it is ready raises the error it printed
(``InputError`` for exit 2, ``FlightAborted`` otherwise), so a bad
``--zenoh-config`` surfaces as the same one-line error in the parent.
"""

from __future__ import annotations

import collections
import os
import selectors
import signal
import subprocess
import sys
import threading
import time
from typing import Sequence

from trajectories.errors import FlightAborted, InputError


def bridge_command(*, instance: int = 0, body: str | None = None, vehicle: str | None = None,
                   zenoh_config: str | None = None, source: str = "zenoh", system: str | None = None,
                   host: str | None = None, speed: float = 1.0, message: str = "odometry",
                   extra: Sequence[str] = (), python: str = sys.executable) -> list[str]:
    """Return the argv that runs ``hil bridge`` with these options."""
    cmd = [python, "-m", "hil", "bridge", "--instance", str(instance), "--source", source, "--message", message,
           "--speed", repr(float(speed))]
    for flag, value in (("--body", body), ("--vehicle", vehicle), ("--zenoh-config", zenoh_config),
                        ("--system", system), ("--host", host)):
        if value is not None:
            cmd += [flag, value]
    return cmd + list(extra)


class BridgeProcess:
    """A running ``hil bridge`` child: ``popen``, ``ready_line``, ``stop()``, ``stderr_text``."""

    def __init__(self, popen: subprocess.Popen, ready_line: str, stderr_lines: collections.deque | None) -> None:
        self.popen = popen
        self.ready_line = ready_line
        self._stderr = stderr_lines

    @property
    def stderr_text(self) -> str:
        """Return the last lines the child wrote to stderr (empty when stderr is inherited)."""
        return "".join(self._stderr or ())

    def stop(self, timeout: float = 5.0) -> int:
        """Send SIGTERM, wait up to ``timeout`` s (then kill), and return the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
            try:
                self.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout)
        if self.popen.stdout is not None:
            self.popen.stdout.close()
        return int(self.popen.returncode)


def _drain(stream, sink: collections.deque | None) -> None:
    # keep reading so the child never blocks on a full pipe; keep only the tail
    for line in stream:
        if sink is not None:
            sink.append(line)
        else:
            sys.stderr.write(line)


def spawn_bridge(*, ready_timeout: float = 20.0, capture_stderr: bool = True, env: dict | None = None,
                 **options) -> BridgeProcess:
    """Start ``hil bridge`` (options as ``bridge_command``) and return once it printed its ready line.

    capture_stderr : keep the child's stderr (last 200 lines) in ``stderr_text``; False copies it to ours.

    Raises
    ------
    InputError / FlightAborted : the child exited first (its ``error:`` line is the message),
        or it was not ready within ``ready_timeout`` seconds.
    """
    cmd = bridge_command(**options)
    popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env={**os.environ, **(env or {})})
    tail: collections.deque = collections.deque(maxlen=200)
    threading.Thread(target=_drain, args=(popen.stderr, tail if capture_stderr else None), daemon=True).start()
    deadline = time.monotonic() + ready_timeout
    sel = selectors.DefaultSelector()
    sel.register(popen.stdout, selectors.EVENT_READ)
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                popen.kill()
                popen.wait()
                raise FlightAborted(f"hil bridge: not ready after {ready_timeout:.0f} s")
            if sel.select(timeout=min(left, 0.5)):
                line = popen.stdout.readline()
                if line.startswith("bridge: ready"):
                    return BridgeProcess(popen, line.strip(), tail if capture_stderr else None)
                if line == "" and popen.wait(5) is not None:
                    time.sleep(0.05)  # let the drain thread take the last stderr lines
                    errors = [t.strip() for t in tail if t.startswith("error:")]
                    text = errors[-1][len("error: "):] if errors else f"hil bridge exited with code {popen.returncode}"
                    raise (InputError if popen.returncode == 2 else FlightAborted)(text)
    finally:
        sel.close()
