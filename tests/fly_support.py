"""What the `hil fly` tests share: running `hil fly` as a user does, following its stderr, reading run directories."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TRIAL = "S3-T3"  # 9.31 s, the shortest bundled trial the default profile accepts
# For flights on the mocap bridge whose subject is not the estimate failsafe: the bridge is a process of its
# own that a sped-up vehicle does not wait for, so the other worker's load can hold its state back past the
# default 0.2 s estimate timeout (50 ms of host time at 4x: seen). The vehicle's own 1 s failsafe still holds.
ROOMY_PROFILE = "[failsafe]\nmocap_timeout_s = 1.0\nlink_timeout_s = 3.0\n"


def roomy_profile(directory: Path) -> str:
    """Write ROOMY_PROFILE as a lab profile in ``directory``; return its path (for ``--profile``)."""
    path = directory / "roomy.toml"
    path.write_text(ROOMY_PROFILE)
    return str(path)


def hil(*args: str) -> list[str]:
    """Return the argv of ``python -m hil ARGS``."""
    return [sys.executable, "-m", "hil", *args]


def env() -> dict[str, str]:
    """Return the child environment (non-interactive plots, unbuffered output)."""
    return dict(os.environ, MPLBACKEND="Agg", PYTHONUNBUFFERED="1")


class Running:
    """A child process whose stderr is read line by line in a thread (so tests can wait for a line)."""

    def __init__(self, argv: list[str]) -> None:
        self.proc = subprocess.Popen(argv, cwd=ROOT, env=env(), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        self._out: list[str] = []
        self._t2 = threading.Thread(target=lambda: self._out.extend(self.proc.stdout), daemon=True)
        self._t2.start()

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def wait_line(self, pattern: str, timeout_s: float) -> re.Match:
        """Return the match of the first new stderr line matching ``pattern``; AssertionError on timeout/exit."""
        end = time.monotonic() + timeout_s
        rx = re.compile(pattern)
        while True:
            left = end - time.monotonic()
            assert left > 0, f"no line matching {pattern!r} within {timeout_s} s; stderr:\n{''.join(self.lines)}"
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                continue
            assert line is not None, f"process exited before {pattern!r}; stderr:\n{''.join(self.lines)}"
            m = rx.search(line)
            if m:
                return m

    def __enter__(self) -> "Running":
        return self

    def __exit__(self, *exc: object) -> None:
        """Never leave `hil fly` running after a failed test: SIGTERM (it lands and stops its children)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def finish(self, timeout_s: float) -> tuple[int, str, str]:
        """Wait for exit; return (code, stdout, stderr). Kills the process if it overstays."""
        try:
            code = self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()
            raise AssertionError(f"hil fly did not exit within {timeout_s} s; stderr:\n{''.join(self.lines)}") from None
        self._t.join(2.0)
        self._t2.join(2.0)
        return code, "".join(self._out), "".join(self.lines)


def fly(out: Path, *extra: str, instance: int, speed: float = 5.0, trial: str = TRIAL,
        timeout_s: float = 120.0) -> tuple[int, str, str]:
    """Run `hil fly TRIAL --vehicle emulated` to completion; return (code, stdout, stderr)."""
    with Running(hil("fly", trial, "--vehicle", "emulated", "--instance", str(instance), "--speed", f"{speed:g}",
                     "--out", str(out), *extra)) as run:
        return run.finish(timeout_s)


def metrics(run_dir: Path) -> dict:
    """Return the parsed metrics.json of a run directory."""
    return json.loads((run_dir / "metrics.json").read_text())


def flight_rows(run_dir: Path) -> list[list[float]]:
    """Return flight.csv rows as floats (header checked)."""
    lines = (run_dir / "flight.csv").read_text().splitlines()
    assert lines[0] == "t,ref_x,ref_y,ref_z,x,y,z"
    return [[float(v) for v in ln.split(",")] for ln in lines[1:] if ln]


def tlog_messages(path: Path) -> tuple[Counter, list]:
    """Return (count per message type, the SET_POSITION_TARGET_LOCAL_NED messages) read back with pymavlink."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="common")
    counts: Counter = Counter()
    setpoints = []
    while True:
        msg = log.recv_match()
        if msg is None:
            break
        counts[msg.get_type()] += 1
        if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            setpoints.append(msg)
    return counts, setpoints


def assert_valid_run_dir(run_dir: Path) -> dict:
    """Assert a (possibly partial) run directory is complete and consistent; return its metrics."""
    for name in ("flight.csv", "telemetry.csv", "session.tlog", "metrics.json", "report.md"):
        assert (run_dir / name).is_file(), f"{name} missing in {run_dir}"
    m = metrics(run_dir)
    rows = flight_rows(run_dir)
    assert m["samples"] == len(rows)
    tele = (run_dir / "telemetry.csv").read_text().splitlines()
    assert tele[0].startswith("host_t,vehicle_t,source,x,y,z")
    counts, _ = tlog_messages(run_dir / "session.tlog")
    assert counts["HEARTBEAT"] > 0
    return m
