"""A sped-up vehicle starved of CPU is not a stale estimate; a silent vehicle still trips the link timeout.

The session feeds the runtime monitor from its receive-thread hook and polls it in `_check`, as `hil fly`
does; the vehicle is a fake that the test speaks for, at 5x real time, 250 messages a host second
(LOCAL_POSITION_NED at 50 Hz of vehicle time). Before the fix the monitor's ages ran on the clock's
extrapolation: 40 ms of host time without a message aged the estimate by the whole 0.2 s timeout.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
import pytest

from hil.replay.plan import Plan
from hil.session import scheduler
from hil.session.landing import Interrupts
from hil.session.outcome import Stop
from hil.session.scheduler import SessionClock
from hil.session.session import Session
from hil.vehicle.dialect import dialect_for
from hil.vehicle.interface import VehicleStatus
from safety.monitor import ABORT
from safety.profile import load_profile

pytestmark = pytest.mark.unit

SPEED = 5.0
HZ = 250.0  # messages per host second


@dataclass
class _Msg:
    kind: str
    time_boot_ms: int

    def get_type(self) -> str:
        return self.kind


class _Vehicle:
    """The part of hil.vehicle.interface.Vehicle a session's receive hook and checks read."""

    url = "udpin:test"

    def __init__(self) -> None:
        self.dialect = dialect_for(12)  # MAV_AUTOPILOT_PX4
        self.listeners: list = []
        self._status = VehicleStatus(heartbeats=1, autopilot=12, pos_zup=(0.0, 0.0, 1.0))

    def add_listener(self, fn) -> None:
        self.listeners.append(fn)

    def status(self) -> VehicleStatus:
        return self._status

    def statustexts_since(self, t: float) -> list[str]:
        return []


def _session() -> tuple[Session, _Vehicle]:
    plan = Plan(t=np.zeros(1), pos=np.zeros((1, 3)), vel=None, acc=None, ref=np.zeros((1, 3)), fps=30.0)
    vehicle = _Vehicle()
    session = Session(vehicle, SessionClock(SPEED), plan, load_profile(None), writer=None, interrupts=Interrupts())
    return session, vehicle


def _speak(vehicle: _Vehicle, w0: float, w1: float, v0: float, estimate: bool = True) -> float:
    """Send the vehicle's telemetry for host times [w0, w1) at SPEED from vehicle time v0; return the vehicle time reached."""
    v = v0
    for k in range(int(round((w1 - w0) * HZ))):
        wall = w0 + k / HZ
        v = v0 + (wall - w0) * SPEED
        kind = "LOCAL_POSITION_NED" if estimate and k % 5 == 0 else "ATTITUDE"
        for fn in vehicle.listeners:
            fn(_Msg(kind, int(round(v * 1000.0))), wall)
    return v


def _flying(monkeypatch, stall_s: float) -> tuple[Session, _Vehicle, float]:
    """A session in the air whose vehicle has been heard for 1 host s, up to ``stall_s`` ago; return it and the last vehicle time.

    The session clock's host time stands still at "now" from here on (``hil.session.scheduler``'s ``time.monotonic``
    only): the ages the checks see are the ones the test sets, however long this process waits for a core.
    """
    session, vehicle = _session()
    now = time.monotonic()
    monkeypatch.setattr("hil.session.scheduler.time", SimpleNamespace(monotonic=lambda: now, sleep=time.sleep))
    v = _speak(vehicle, now - stall_s - 1.0, now - stall_s - 0.5, 10.0)
    session._connect()  # the monitor starts: it hears the vehicle from here on
    session.clock.start()
    session.monitor.watch_estimate = True  # as OFFBOARD confirmed turns it on
    session.airborne = True
    v = _speak(vehicle, now - stall_s - 0.5 + 1 / HZ, now - stall_s, v + SPEED / HZ)
    return session, vehicle, v


def test_a_starved_sped_up_vehicle_does_not_make_its_estimate_stale(monkeypatch):
    # 0.1 s of host time unheard is 0.5 s at 5x on the clock's extrapolation, 2.5 times the 0.2 s timeout;
    # the vehicle did not run meanwhile (it is the one starved), so nothing is stale
    session, _, _ = _flying(monkeypatch, stall_s=0.1)
    session._check()  # raises Stop when a failsafe fired
    assert session.monitor.triggers() == []


def test_a_silent_vehicle_still_aborts_on_the_link_timeout(monkeypatch):
    session, _, _ = _flying(monkeypatch, stall_s=1.2)  # link_timeout_s 1.0: host seconds, as a real vehicle's
    with pytest.raises(Stop) as stop:
        session._check()
    kinds = {t.kind: t for t in session.monitor.triggers()}
    assert set(kinds) == {"estimate", "link"} and kinds["link"].action == ABORT
    assert "no vehicle telemetry for 1.2" in kinds["link"].cause
    assert stop.value.action in ("land", ABORT)


def test_an_estimate_dropout_of_a_running_vehicle_fires_in_vehicle_time(monkeypatch):
    # the vehicle runs (its ATTITUDE keeps coming) but LOCAL_POSITION_NED stops: 0.25 s of vehicle time is
    # 50 ms of host time at 5x, and that is stale, as it would be at real time after 0.25 s
    session, vehicle, v = _flying(monkeypatch, stall_s=0.06)
    now = scheduler.time.monotonic()  # the host time the checks see
    _speak(vehicle, now - 0.06, now, v + SPEED / HZ, estimate=False)
    with pytest.raises(Stop) as stop:
        session._check()
    assert stop.value.trigger is not None and stop.value.trigger.kind == "estimate"
    assert "mocap_timeout_s 0.2" in stop.value.trigger.cause


def test_observed_clock_stands_still_with_the_vehicle_but_runs_at_real_time_when_unheard():
    clock = SessionClock(SPEED)
    w = time.monotonic()
    for k in range(251):
        clock.observe(w - 1.0 + k / HZ, int(round((10.0 + k / HZ * SPEED) * 1000.0)))
    clock.start()
    last = w - 1.0 + 250 / HZ
    assert clock.observed_at(last) == pytest.approx(15.0)
    # unheard, the extrapolation the setpoints are due on runs at 5x; the observed clock at real time
    assert clock.at(last + 0.1) == pytest.approx(15.5, abs=0.01)
    assert clock.observed_at(last + 0.1) == pytest.approx(15.1, abs=1e-6)
