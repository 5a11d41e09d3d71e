"""Runtime monitors: a fence breach or stale mocap -> the profile's failsafe, a lost link -> abort; the first latches."""

import json

import pytest

from safety.monitor import RuntimeMonitor
from safety.profile import DEFAULT_PROFILE, profile_from_mapping

pytestmark = pytest.mark.unit

HOLD = profile_from_mapping({"failsafe": {"action": "hold", "mocap_timeout_s": 0.5, "link_timeout_s": 2.0}})


def healthy(mon, t):
    mon.update_link(t)
    mon.update_estimate(t)
    mon.update_position(t, (0.0, 0.0, 1.0))


def test_quiet_flight_triggers_nothing():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0)
    for k in range(300):
        healthy(mon, k / 100)
        assert mon.poll(k / 100) is None
    assert mon.triggers() == [] and mon.failsafe_record() is None


def test_vehicle_outside_the_fence_triggers_the_failsafe_action():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0)
    healthy(mon, 0.0)
    # inside the fence but outside the margin: the margin is the room for tracking error, no trigger
    assert mon.update_position(0.1, (0.0, 0.0, 1.95)) is None and mon.poll(0.1) is None
    trig = mon.update_position(0.2, (0.0, 0.0, 2.03))
    assert trig is not None and trig.action == "land" and trig.kind == "fence" and trig.t == 0.2
    assert "z = 2.030 m beyond 2.000 m" in trig.cause
    assert mon.poll(0.25) is trig


def test_fence_failsafe_uses_the_profiles_action():
    mon = RuntimeMonitor(HOLD, t0=0.0)
    trig = mon.update_position(1.0, (-1.2, 0.0, 1.0))
    assert trig.action == "hold" and "x = -1.200 m beyond -1.000 m" in trig.cause


def test_non_finite_position_is_a_fence_trigger():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0)
    trig = mon.update_position(0.5, (float("nan"), 0.0, 1.0))
    assert trig.kind == "fence" and trig.action == "land" and "not finite" in trig.cause


def test_stale_mocap_triggers_failsafe_after_mocap_timeout():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0)
    healthy(mon, 1.0)
    mon.update_link(1.15)
    assert mon.poll(1.15) is None  # 0.15 s old: within 0.2 s
    mon.update_link(1.25)
    trig = mon.poll(1.25)
    assert trig is not None and trig.kind == "estimate" and trig.action == "land" and trig.t == 1.25
    assert "0.250 s old" in trig.cause and "mocap_timeout_s 0.2" in trig.cause


def test_estimate_never_received_counts_from_t0():
    mon = RuntimeMonitor(HOLD, t0=10.0)
    mon.update_link(10.4)
    assert mon.poll(10.4) is None
    mon.update_link(10.6)
    trig = mon.poll(10.6)
    assert trig.kind == "estimate" and trig.action == "hold" and "none received" in trig.cause


def test_estimate_not_watched_when_the_flight_has_no_mocap():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0, watch_estimate=False)
    for k in range(50):
        mon.update_link(k / 10)
        assert mon.poll(k / 10) is None


def test_lost_link_aborts_after_link_timeout():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0, watch_estimate=False)
    mon.update_link(3.0)
    assert mon.poll(3.9) is None
    trig = mon.poll(4.05)
    assert trig.action == "abort" and trig.kind == "link" and "1.050 s" in trig.cause


def test_first_trigger_latches_and_later_causes_are_still_recorded():
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0)
    healthy(mon, 0.0)
    first = mon.update_position(0.1, (0.0, 0.0, 0.1))  # below the fence floor
    mon.update_position(0.2, (0.0, 0.0, 0.05))  # same kind again: not a new trigger
    assert mon.poll(0.3) is first  # mocap is 0.3 s old now: recorded, but the fence trigger stays latched
    assert mon.poll(5.0) is first  # link lost too
    kinds = [tr.kind for tr in mon.triggers()]
    assert kinds == ["fence", "estimate", "link"]
    assert [tr.action for tr in mon.triggers()] == ["land", "land", "abort"]
    assert mon.failsafe_record() == first.as_dict()
    records = json.loads(json.dumps(mon.records()))  # JSON-ready for the run directory
    assert records[0]["cause"].startswith("vehicle left the fence: z = 0.100 m beyond 0.200 m")
    assert records[2] == {"t": 5.0, "cause": pytest.approx(records[2]["cause"]), "action": "abort", "kind": "link"}
