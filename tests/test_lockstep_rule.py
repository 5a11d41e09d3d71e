"""The lockstep rule alone (firmware_model/px4/lockstep.py): when vehicle time waits for the host, and how long."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from firmware_model.px4 import lockstep
from firmware_model.px4.lockstep import LEAD_S, WAIT_S, SetpointLockstep
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.unit


@dataclass
class FakeCommander:
    mode: Px4Mode = Px4Mode.OFFBOARD
    setpoint_t: float | None = 10.0


@dataclass
class FakeClock:
    t: float = 10.0


@pytest.fixture
def wall(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(lockstep.time, "monotonic", lambda: now[0])
    return now


def test_only_an_offboard_stream_that_fell_behind_holds(wall):
    cmd, clock = FakeCommander(), FakeClock()
    rule = SetpointLockstep(cmd, clock)  # type: ignore[arg-type]
    clock.t = 10.0 + LEAD_S - 0.01
    assert not rule()  # the newest setpoint is within LEAD_S
    clock.t = 10.0 + LEAD_S + 0.01
    assert rule()  # behind: vehicle time stands
    cmd.mode = Px4Mode.HOLD
    assert not rule()  # outside OFFBOARD nothing is waited for
    cmd.mode, cmd.setpoint_t = Px4Mode.OFFBOARD, None
    assert not rule()  # no stream yet


def test_a_wait_lasts_at_most_wait_s_of_wall_time_and_is_counted(wall):
    cmd, clock = FakeCommander(), FakeClock(10.0 + LEAD_S + 0.01)
    rule = SetpointLockstep(cmd, clock)  # type: ignore[arg-type]
    assert rule()
    wall[0] += WAIT_S - 0.01
    assert rule()  # still waiting
    wall[0] += 0.02
    assert not rule()  # a stream stopped on purpose: the vehicle runs on (its failsafe is its own)
    clock.t += 5.0
    assert not rule()  # and keeps running while the stream stays away
    cmd.setpoint_t = clock.t  # the host is back
    assert not rule()
    assert rule.waits == 1 and rule.stood_s == pytest.approx(WAIT_S)
    clock.t += LEAD_S + 0.01
    assert rule()  # a new wait
    wall[0] += 0.3
    cmd.setpoint_t = clock.t  # caught up after 0.3 s
    assert not rule()
    assert rule.waits == 2 and rule.stood_s == pytest.approx(WAIT_S + 0.3)


def test_a_bridge_whose_estimates_fell_behind_holds_in_any_mode(wall):
    from firmware_model.px4.lockstep import VISION_LEAD_S

    seen = [None]
    cmd, clock = FakeCommander(mode=Px4Mode.HOLD, setpoint_t=None), FakeClock()
    rule = SetpointLockstep(cmd, clock, lambda: seen[0])  # type: ignore[arg-type]
    assert not rule()  # no estimate yet: the bridge is not in the loop
    seen[0] = clock.t - VISION_LEAD_S + 0.01
    assert not rule()
    seen[0] = clock.t - VISION_LEAD_S - 0.01
    assert rule()  # behind: vehicle time stands, outside OFFBOARD too
    wall[0] += WAIT_S + 0.01
    assert not rule()  # a bridge gone for good: the vehicle runs on (its estimate failsafe is its own)
