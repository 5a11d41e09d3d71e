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


class RunQueue:
    """A host run-queue clock the test moves by hand: the seconds the host waited for a CPU."""

    def __init__(self) -> None:
        self.s = 0.0

    def __call__(self) -> float:
        return self.s


def test_a_host_stall_is_not_taken_for_a_stale_estimate_or_a_lost_link():
    # a busy machine keeps the whole host off the CPU for 1.5 s: its receive threads read nothing meanwhile, so
    # the carried clock says 1.5 s without a sample, while the socket holds fresh ones the host has not read
    waited = RunQueue()
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0, stalled=waited)
    for k in range(10):
        healthy(mon, k * 0.01)
        assert mon.poll(k * 0.01) is None
    waited.s = 1.5
    assert mon.poll(1.59) is None  # 1.5 s unheard, all of it waiting for a CPU: no failsafe, no abort
    healthy(mon, 1.6)  # the receive thread drains the socket
    assert mon.poll(1.6) is None and mon.triggers() == []


def test_an_estimate_that_died_during_a_stall_fires_once_the_host_has_run_for_the_timeout():
    waited = RunQueue()
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0, stalled=waited)
    healthy(mon, 0.0)
    assert mon.poll(0.0) is None
    waited.s = 0.9
    mon.update_link(1.0)
    assert mon.poll(1.0) is None  # 0.1 s of running since the estimate, 0.9 s off the CPU
    fired, t = None, 1.0
    while fired is None and t < 2.0:
        t = round(t + 0.01, 2)
        mon.update_link(t)  # the vehicle is heard, the estimate is not
        fired = mon.poll(t)
    assert fired is not None and fired.kind == "estimate" and fired.t == pytest.approx(1.105, abs=0.006)
    assert "0.900 s of host stall not counted" in fired.cause


def test_a_host_that_waits_on_its_own_is_not_stalled():
    # the session blocked in its own wait (a command's ack) for 0.5 s, on the CPU whenever it wanted: the
    # run-queue clock did not move, so the silence counts in full
    mon = RuntimeMonitor(DEFAULT_PROFILE, t0=0.0, stalled=RunQueue())
    healthy(mon, 0.0)
    assert mon.poll(0.0) is None
    mon.update_link(0.5)
    trig = mon.poll(0.5)
    assert trig is not None and trig.kind == "estimate" and "0.500 s old (" in trig.cause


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
