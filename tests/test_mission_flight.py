"""AUTO.MISSION flown by the vehicle core: waypoints passed within their acceptance radius, reached reported,
pause and resume, and the fence held, in lockstep with the test (no process, no socket)."""

from __future__ import annotations

import math

import pytest
from mission_support import M, MissionBench, fence_vertex, lab_item

from firmware_model.px4 import mission
from firmware_model.px4.commander import MAV_RESULT_ACCEPTED
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.sim

CORNERS = [(0.0, 0.0, 1.0), (0.6, 0.0, 1.0), (0.6, 0.6, 1.3), (0.0, 0.6, 1.0)]
RADIUS = 0.1  # m, each waypoint's acceptance radius (param2)
RTL = (M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)


def _fly(bench: MissionBench, seconds: float, until) -> dict:
    seen: dict = {"reached": [], "current": [], "texts": [], "path": []}
    for _ in range(int(seconds / 0.05)):
        for m in bench.run(0.05):
            kind = m.get_type()
            if kind == "MISSION_ITEM_REACHED":
                seen["reached"].append(m.seq)
            elif kind == "MISSION_CURRENT":
                seen["current"].append((m.seq, m.total, m.mission_state))
            elif kind == "STATUSTEXT":
                seen["texts"].append(m.text)
        seen["path"].append(bench.core.stack.truth().pos)
        if until():
            break
    return seen


def test_a_mission_flies_each_waypoint_within_its_radius_reports_them_and_returns_home():
    bench = MissionBench()
    bench.core.params.set("NAV_MC_ALT_RAD", 0.1)
    assert bench.upload([lab_item(*p, acceptance_m=RADIUS) for p in CORNERS] + [RTL])[0] == [M.MAV_MISSION_ACCEPTED]
    cmd = bench.core.commander
    assert cmd.arm(bench.core.t) == MAV_RESULT_ACCEPTED
    assert cmd.set_mode(Px4Mode.MISSION, bench.core.t) == MAV_RESULT_ACCEPTED  # on the ground: it climbs first
    seen = _fly(bench, 40.0, lambda: not cmd.armed)
    assert not cmd.armed and cmd.mode is Px4Mode.MISSION  # landed at home, disarmed after COM_DISARM_LAND
    assert sorted(set(seen["reached"])) == [0, 1, 2, 3, 4]
    assert seen["reached"].index(3) > seen["reached"].index(2) > seen["reached"].index(1)
    for x, y, z in CORNERS:  # the true position passed each waypoint within its radius (and its height)
        assert min(math.hypot(p[0] - x, p[1] - y) for p in seen["path"] if abs(p[2] - z) < 0.1) < RADIUS
    assert all(p[2] < 2.0 and abs(p[0]) < 1.0 and abs(p[1]) < 1.0 for p in seen["path"])  # inside the room
    assert seen["current"][-1] == (4, 5, M.MISSION_STATE_COMPLETE)
    end = seen["path"][-1]
    assert math.hypot(end[0], end[1]) < 0.05 and end[2] < 0.01  # on the floor at home
    assert "Mission finished, landed" in seen["texts"]


def test_hold_pauses_a_mission_and_auto_mission_resumes_it_at_the_current_item():
    bench = MissionBench()
    bench.core.params.set("NAV_MC_ALT_RAD", 0.1)
    bench.upload([lab_item(*p, acceptance_m=RADIUS) for p in CORNERS])
    cmd, flight = bench.core.commander, bench.core.missions.flight
    cmd.arm(bench.core.t)
    cmd.set_mode(Px4Mode.MISSION, bench.core.t)
    _fly(bench, 20.0, lambda: flight.reached >= 1)
    assert cmd.set_mode(Px4Mode.HOLD, bench.core.t) == MAV_RESULT_ACCEPTED
    paused = bench.core.stack.truth().pos
    seen = _fly(bench, 3.0, lambda: False)
    assert math.dist(bench.core.stack.truth().pos, paused) < 0.1 and flight.current == 2
    assert seen["current"][-1][2] == M.MISSION_STATE_PAUSED
    assert cmd.set_mode(Px4Mode.MISSION, bench.core.t) == MAV_RESULT_ACCEPTED
    seen = _fly(bench, 20.0, lambda: flight.finished)
    fresh = [seq for seq in seen["reached"] if seq != 1]  # item 1's MISSION_ITEM_REACHED repeats (PX4: 10 times)
    assert flight.finished and fresh[0] == 2 and 3 in fresh


def test_a_fence_shrunk_under_a_flying_mission_stops_it_inside():
    bench = MissionBench()
    bench.upload([lab_item(*p, acceptance_m=RADIUS) for p in CORNERS])
    cmd = bench.core.commander
    cmd.arm(bench.core.t)
    cmd.set_mode(Px4Mode.MISSION, bench.core.t)
    _fly(bench, 20.0, lambda: bench.core.missions.flight.reached >= 0)
    west = [fence_vertex(x, y, 4) for x, y in ((-0.9, -0.9), (0.3, -0.9), (0.3, 0.9), (-0.9, 0.9))]
    assert bench.upload(west, mission.FENCE)[0] == [M.MAV_MISSION_ACCEPTED]
    assert cmd.mode is Px4Mode.HOLD  # the rest of the mission leaves the new fence: not flown
    seen = _fly(bench, 3.0, lambda: False)
    assert max(p[0] for p in seen["path"]) < 0.3
