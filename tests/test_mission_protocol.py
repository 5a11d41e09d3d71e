"""The mission protocol as PX4's mission manager answers it, against the socket-free vehicle core."""

from __future__ import annotations

import math

import pytest
from mission_support import CLIENT, M, MissionBench, fence_vertex, lab_item

from firmware_model.px4 import mission
from firmware_model.px4.commander import MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.unit

SQUARE = [lab_item(0.0, 0.0, 1.0), lab_item(0.5, 0.0, 1.0), lab_item(0.5, 0.5, 1.2)]


def _same(sent: tuple, got) -> bool:
    frame, command, p1, p2, p3, p4, x, y, z = sent
    # parameters travel as float32: equal to that precision, NaN as NaN
    params_equal = all(abs(a - b) < 1e-6 or (math.isnan(a) and math.isnan(b)) for a, b in
                       zip((p1, p2, p3, p4), (got.param1, got.param2, got.param3, got.param4), strict=True))
    return (got.frame, got.command, got.x, got.y) == (frame, command, x, y) and params_equal and abs(got.z - z) < 1e-6


def test_mission_uploads_downloads_equal_and_clears():
    bench = MissionBench()
    acks, texts = bench.upload(SQUARE)
    assert acks == [M.MAV_MISSION_ACCEPTED] and texts == []
    items = bench.download()
    assert len(items) == 3 and all(_same(s, g) for s, g in zip(SQUARE, items, strict=True))
    assert [i.current for i in items] == [1, 0, 0]  # item 0 is the one flown next
    assert all((i.target_system, i.target_component) == CLIENT for i in items)
    replies = bench.send("mission_clear_all", bench.core.sysid, 1, mission.MISSION)
    assert [m.type for m in replies if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED]
    assert bench.download() == []


def test_mission_with_a_waypoint_outside_the_fence_is_refused_naming_it_and_the_old_one_kept():
    bench = MissionBench()
    assert bench.upload(SQUARE)[0] == [M.MAV_MISSION_ACCEPTED]
    acks, texts = bench.upload([lab_item(0.0, 0.0, 1.0), lab_item(3.0, 0.0, 1.0)])
    assert acks == [M.MAV_MISSION_ERROR]
    assert "item 1 is outside the geofence: x = 3.00 m" in "".join(texts)
    assert len(bench.download()) == 3  # a refused transfer leaves the stored mission as it was
    # above the room's ceiling is outside too, and so is a leg: item 1 is inside, the way there is not
    assert bench.upload([lab_item(0.0, 0.0, 2.5)])[0] == [M.MAV_MISSION_ERROR]


def test_items_px4_refuses_get_px4s_result_codes():
    bench = MissionBench()
    local_ned = (M.MAV_FRAME_LOCAL_NED, *SQUARE[0][1:])
    assert bench.upload([local_ned])[0] == [M.MAV_MISSION_UNSUPPORTED_FRAME]
    gripper = (*SQUARE[0][:1], M.MAV_CMD_DO_GRIPPER, *SQUARE[0][2:])
    assert bench.upload([gripper])[0] == [M.MAV_MISSION_UNSUPPORTED]
    assert bench.upload([fence_vertex(0.0, 0.0, 3)])[0] == [M.MAV_MISSION_ERROR]  # a fence item in a mission
    replies = bench.send("mission_count", bench.core.sysid, 1, mission.MAX_COUNT[mission.FENCE] + 1, mission.FENCE)
    assert [m.type for m in replies if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_NO_SPACE]
    two = [fence_vertex(0.0, 0.0, 2), fence_vertex(0.5, 0.0, 2)]
    assert bench.upload(two, mission.FENCE)[0] == [M.MAV_MISSION_ERROR]  # a polygon needs 3 vertices


def test_a_lost_request_is_repeated_and_a_silent_transfer_is_dropped():
    bench = MissionBench()
    mm = bench.core.missions
    bench.send("mission_count", bench.core.sysid, 1, 2, mission.MISSION)
    wall = mm._last_sent
    mm.tick(bench.links, bench.core.t, wall + mission.RETRY_TIMEOUT_S + 0.01)
    again = [m for m in bench.link.received() if m.get_type() == "MISSION_REQUEST_INT"]
    assert [m.seq for m in again] == [0]
    # another client meanwhile is turned away with PX4's code
    other = M.MAVLink(None, srcSystem=200, srcComponent=1)
    wire = M.MAVLink(None).parse_buffer(other.mission_count_encode(bench.core.sysid, 1, 1, 0).pack(other))[0]
    bench.handler.handle(bench.link, wire)
    assert [m.type for m in bench.link.received() if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ERROR]
    mm.tick(bench.links, bench.core.t, wall + mission.PROTOCOL_TIMEOUT_S + 1.0)
    assert mm.state == mission.IDLE and any("timed out" in m.text for m in bench.link.received()
                                            if m.get_type() == "STATUSTEXT")
    assert bench.upload(SQUARE)[0] == [M.MAV_MISSION_ACCEPTED]  # a new transfer starts afresh


def test_float_mission_items_round_trip_through_mission_request():
    bench = MissionBench()
    lat, lon = SQUARE[1][6] * 1e-7, SQUARE[1][7] * 1e-7
    floats = [(M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.2, 0.0, 0.0, lat, lon, 1.0)]
    assert bench.upload(floats, as_int=False)[0] == [M.MAV_MISSION_ACCEPTED]
    bench.send("mission_request_list", bench.core.sysid, 1, 0)
    (item,) = [m for m in bench.send("mission_request", bench.core.sysid, 1, 0, 0) if m.get_type() == "MISSION_ITEM"]
    assert item.frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT and item.x == pytest.approx(lat, abs=1e-5)  # float32 degrees
    assert item.param2 == pytest.approx(0.2)


def test_a_fence_inside_the_room_applies_and_one_that_would_widen_it_is_refused():
    bench = MissionBench()
    fence = bench.core.fence
    wide = [fence_vertex(x, y, 4) for x, y in ((-3.0, -3.0), (3.0, -3.0), (3.0, 3.0), (-3.0, 3.0))]
    acks, texts = bench.upload(wide, mission.FENCE)
    assert acks == [M.MAV_MISSION_ERROR] and "would widen the lab's fence" in "".join(texts)
    assert fence.zones == () and fence.breach((0.8, 0.8, 1.0)) is None
    inside = [fence_vertex(x, y, 4) for x, y in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))]
    assert bench.upload(inside, mission.FENCE)[0] == [M.MAV_MISSION_ACCEPTED]
    assert fence.breach((0.8, 0.8, 1.0)) is not None and fence.breach((0.2, -0.3, 1.0)) is None
    assert len(bench.download(mission.FENCE)) == 4
    # a mission that the new fence no longer holds is refused
    assert bench.upload([lab_item(0.8, 0.0, 1.0)])[0] == [M.MAV_MISSION_ERROR]
    bench.send("mission_clear_all", bench.core.sysid, 1, mission.FENCE)
    assert fence.zones == ()


def test_auto_mission_is_refused_without_a_mission_and_after_a_fence_excludes_it():
    bench = MissionBench()
    cmd = bench.core.commander
    assert cmd.set_mode(Px4Mode.MISSION, bench.core.t) == MAV_RESULT_TEMPORARILY_REJECTED
    assert bench.upload(SQUARE)[0] == [M.MAV_MISSION_ACCEPTED]
    assert cmd.set_mode(Px4Mode.MISSION, bench.core.t) == MAV_RESULT_ACCEPTED
    cmd.set_mode(Px4Mode.HOLD, bench.core.t)
    hole = [(*fence_vertex(x, y, 4, inclusion=False),) for x, y in ((0.3, -0.2), (0.7, -0.2), (0.7, 0.2), (0.3, 0.2))]
    assert bench.upload(hole, mission.FENCE)[0] == [M.MAV_MISSION_ACCEPTED]  # an exclusion zone only shrinks
    assert cmd.set_mode(Px4Mode.MISSION, bench.core.t) == MAV_RESULT_TEMPORARILY_REJECTED
    assert any("item 1 is outside the geofence" in text for _, text in cmd.messages)


def test_mission_set_current_is_answered_with_mission_current():
    bench = MissionBench()
    bench.upload(SQUARE)
    replies = bench.send("mission_set_current", bench.core.sysid, 1, 2)
    assert [m.seq for m in replies if m.get_type() == "MISSION_CURRENT"] == [2]
    assert [i.current for i in bench.download()] == [0, 0, 1]
    replies = bench.send("mission_set_current", bench.core.sysid, 1, 7)
    assert "item 7 is not in the mission" in "".join(m.text for m in replies if m.get_type() == "STATUSTEXT")


def test_a_client_that_refuses_float_requests_is_asked_again_with_mission_request_int():
    bench = MissionBench()
    bench.upload([(M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.2, 0.0, 0.0,
                   SQUARE[0][6] * 1e-7, SQUARE[0][7] * 1e-7, 1.0)], as_int=False)  # this link now speaks float
    replies = bench.send("mission_count", bench.core.sysid, 1, 1, mission.MISSION)
    assert [m.get_type() for m in replies] == ["MISSION_REQUEST"]
    # MAVSDK answers a float request with MAV_MISSION_UNSUPPORTED: PX4 switches to MISSION_REQUEST_INT
    replies = bench.send("mission_ack", bench.core.sysid, 1, M.MAV_MISSION_UNSUPPORTED, mission.MISSION)
    assert [(m.get_type(), m.seq) for m in replies] == [("MISSION_REQUEST_INT", 0)]
