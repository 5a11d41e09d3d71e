"""Session behaviours of `hil fly`, flown in this process against the emulated vehicle over an in-memory link.

`hil fly --vehicle URL` runs here as a user runs it (``hil.cli.main``: exit code, stderr, run directory); the
vehicle is ``firmware_model.px4.vehicle.Vehicle`` in a thread, in lockstep with the host (tests/memory_link.py),
so a busy machine makes these tests slower, never different. Faults are the vehicle's own options (loss,
latency, an estimate dropout) or what the test does to it mid-flight (signals, silence).
"""

from __future__ import annotations

import os
import re
import signal
import sys
from collections.abc import Callable

import pytest
from fly_support import TRIAL, assert_valid_run_dir
from foxglove_check import check_poses, read_session
from memory_link import URL, in_process_vehicle

from firmware_model.px4.vehicle import VehicleConfig
from hil.cli import main
from hil.rundir.foxglove import ERROR, INFO, WARNING

pytestmark = pytest.mark.sim

MID_REPLAY = r"fly: replay +([2-9]\d)\.\d%"  # a progress line past 20 %
SPEED = 5.0


class Stderr:
    """sys.stderr for the run: keeps every line and calls ``on[pattern]`` (once) when a line matches it."""

    def __init__(self, on: dict[str, Callable[[], None]]) -> None:
        self.text = ""
        self._on = dict(on)

    def write(self, s: str) -> int:
        self.text += s
        for pattern in [p for p in self._on if re.search(p, s)]:
            self._on.pop(pattern)()
        return len(s)

    def flush(self) -> None:
        pass

    def isatty(self) -> bool:
        return False


def _interrupt() -> None:
    os.kill(os.getpid(), signal.SIGINT)  # as Ctrl-C: `hil fly`'s handler is installed for the flight


def _fly(monkeypatch, tmp_path, *args: str, config: VehicleConfig | None = None,
         on: dict[str, Callable[[], None]] | None = None, vehicle_hook=None) -> tuple[int, str]:
    err = Stderr(on or {})
    monkeypatch.setattr(sys, "stderr", err)
    with in_process_vehicle(monkeypatch, config or VehicleConfig(speed=SPEED)) as vehicle:
        if vehicle_hook is not None:
            vehicle_hook(vehicle, err)
        code = main(["fly", args[0] if args else TRIAL, "--vehicle", URL, "--out", str(tmp_path / "run"), *args[1:]])
    return code, err.text


def test_a_plain_session_completes_over_the_in_memory_link(monkeypatch, tmp_path):
    code, stderr = _fly(monkeypatch, tmp_path)
    assert code == 0, stderr
    m = assert_valid_run_dir(tmp_path / "run")
    assert m["fly"]["result"] == "completed" and m["samples"] == 280 and m["fly"]["landed"] is True
    # position mode: the reference asked for is the guard's shaping of the placed path (kind guard), as simulate's
    f = m["feasible"]
    assert f["kind"] == "guard" and 0.0 <= f["max_deviation_m"] < 0.02 and set(f["mse"]) == {"x", "z"}
    assert f["mse"]["z"] <= m["mse"]["z"] * 1.5  # the shaping is small: scored either way, the flight is close
    _assert_foxglove_draws_the_session(tmp_path / "run" / "session.mcap")


def _assert_foxglove_draws_the_session(path) -> list:
    """Assert session.mcap's Foxglove channels restate its records (schemas, frames, numbers); return its messages."""
    messages = read_session(path)  # every Foxglove message validated against Foxglove's schema
    counts = check_poses(messages)  # each pose: its record's numbers, frame world
    ours: dict[str, int] = {}
    for topic, _, _, _ in messages:
        ours[topic] = ours.get(topic, 0) + 1
    first_q = next(k for k, m in enumerate(messages) if m[0] == "/vehicle/attitude")
    paired = sum(1 for m in messages[first_q:] if m[0] == "/vehicle/local_position")  # a pose needs an attitude
    assert counts["/fence"] == counts["/reference"] == 1
    assert counts["/setpoint/pose"] == ours["/setpoint"] > 280  # the replay's 280 and the hover points around it
    assert counts["/tf"] == counts["/vehicle/pose"] == paired > 1000
    assert counts["/log"] == ours["/events"] + ours.get("/vehicle/statustext", 0)
    return messages


def test_second_ctrl_c_force_disarms_at_once(monkeypatch, tmp_path):
    code, stderr = _fly(monkeypatch, tmp_path, on={MID_REPLAY: _interrupt, r"fly: interrupted by SIGINT": _interrupt})
    assert code == 1, stderr
    assert "fly: second interrupt: force disarm" in stderr
    m = assert_valid_run_dir(tmp_path / "run")
    assert m["fly"]["result"] == "aborted"
    # issue 14: forced at altitude, the vehicle dropped; before, this was recorded as landed: true
    assert m["fly"]["landed"] is False and "the vehicle drops" in stderr
    logs = [(doc["level"], doc["message"]) for topic, _, doc, _ in
            _assert_foxglove_draws_the_session(tmp_path / "run" / "session.mcap") if topic == "/log"]
    assert (INFO, "Armed") in logs  # the vehicle's STATUSTEXT, at its severity
    assert any(level == WARNING and "force disarm" in text for level, text in logs), logs
    assert any(level == ERROR and text.startswith("fly: ABORTED") for level, text in logs), logs


def test_fly_aborts_when_the_vehicle_refuses_a_gain(monkeypatch, tmp_path):
    # The host bounds GAINS.toml to the band it knows (hil.inputs.gains); a vehicle with a narrower one (another
    # firmware, other limits) still refuses at PARAM_SET, and fly must say so before arming. Here the host's
    # bound is widened so the emulated vehicle's own band (1..4) is the one that refuses.
    import hil.inputs.gains

    monkeypatch.setattr(hil.inputs.gains, "_band", lambda controller, gain: (0.0, 100.0))
    gains = tmp_path / "g.toml"
    gains.write_text('[pid]\n"posCtlPid.xKp" = 0.5\n"posCtlPid.yKp" = 0.5\n')  # below the vehicle's band (1..4)
    code, stderr = _fly(monkeypatch, tmp_path, TRIAL, "--gains", str(gains))
    assert code == 1 and "PARAM_SET CF_PID_XY_KP = 0.5 refused (the vehicle keeps 2)" in stderr, stderr
    assert "fly: arm" not in stderr  # refused in preflight: nothing armed


def test_vehicle_gone_silent_mid_flight_trips_the_monitors_and_aborts(monkeypatch, tmp_path):
    """The vehicle goes silent mid-replay: its estimate goes stale (0.2 s), then the link (1 s): exit 1."""
    def hook(vehicle, err):
        err._on[MID_REPLAY] = lambda: setattr(vehicle.links[0]._sock, "_out", None)  # it sends nothing from now on
    code, stderr = _fly(monkeypatch, tmp_path, vehicle_hook=hook)
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last.startswith("error: failsafe (estimate)") and "-> land" in last
    assert "then no vehicle telemetry" in last and "landing not confirmed" in last
    m = assert_valid_run_dir(tmp_path / "run")
    assert m["safety"]["failsafe"]["kind"] == "estimate" and m["fly"]["result"] == "aborted"
    assert [t["kind"] for t in m["fly"]["triggers"]] == ["estimate", "link"]
    assert m["fly"]["triggers"][1]["action"] == "abort" and m["fly"]["landed"] is False
    assert 0 < m["samples"] < 280
