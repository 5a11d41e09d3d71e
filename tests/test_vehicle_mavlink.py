"""The emulated vehicle over real UDP, seen by pymavlink as a ground station sees PX4 SITL."""

from __future__ import annotations

import math
import os
import struct
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink: a v1 mavutil would rebuild its codec (and drop signing) on the first v2 frame
from emulate_harness import command, connect, send_setpoint, set_mode, start_emulator, wait_for
from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.integration

M = mavutil.mavlink
SPEED = 4.0
NAN = float("nan")


@pytest.fixture(scope="module")
def emu(module_instance):
    e = start_emulator(module_instance, speed=SPEED)
    yield e
    assert e.stop() == 0


@pytest.fixture
def conn(emu):
    c = connect(emu)
    yield c
    c.close()


def _param(conn, name: str, timeout: float = 3.0):
    conn.mav.param_request_read_send(conn.target_system, 1, name.encode(), -1)
    return wait_for(conn, lambda m: m.param_id == name, "PARAM_VALUE", timeout)


def _set_param(conn, name: str, value: float, ptype: int):
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == M.MAV_PARAM_TYPE_INT32 else value
    conn.mav.param_set_send(conn.target_system, 1, name.encode(), wire, ptype)
    return wait_for(conn, lambda m: m.param_id == name, "PARAM_VALUE", 3.0)


def test_heartbeat_is_a_px4_quadrotor_and_pymavlink_reads_hold(emu, conn):
    hb = wait_for(conn, lambda m: m.get_srcSystem() == emu.sysid, "HEARTBEAT", 3.0)
    assert hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == Px4Mode.HOLD.custom_mode and hb.system_status == M.MAV_STATE_STANDBY
    assert mavutil.mode_string_v10(hb) == "LOITER"  # PX4's AUTO.LOITER, QGC's "Hold"
    assert conn.mavlink20()


def test_autopilot_version_answers_request_message_with_px4_capabilities(conn):
    assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    av = wait_for(conn, lambda m: True, "AUTOPILOT_VERSION", 3.0)
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert av.capabilities & cap
    assert command(conn, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == M.MAV_RESULT_ACCEPTED
    assert wait_for(conn, lambda m: True, "AUTOPILOT_VERSION", 3.0) is not None


def test_param_set_get_round_trip_with_px4_bytewise_int_encoding(conn):
    pv = _set_param(conn, "MIS_TAKEOFF_ALT", 1.25, M.MAV_PARAM_TYPE_REAL32)
    assert pv.param_type == M.MAV_PARAM_TYPE_REAL32 and pv.param_value == pytest.approx(1.25)
    pv = _set_param(conn, "COM_OBL_RC_ACT", 4, M.MAV_PARAM_TYPE_INT32)
    assert pv.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4  # the int's bytes, not 4.0
    assert pv.param_value != 4.0
    # an unsupported action is refused: the answer carries the value still in force
    pv = _set_param(conn, "COM_OBL_RC_ACT", 2, M.MAV_PARAM_TYPE_INT32)
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    read = _param(conn, "MIS_TAKEOFF_ALT")
    conn.mav.param_request_read_send(conn.target_system, 1, b"", read.param_index)
    by_index = wait_for(conn, lambda m: m.param_index == read.param_index, "PARAM_VALUE", 3.0)
    assert by_index.param_id == "MIS_TAKEOFF_ALT" and by_index.param_value == pytest.approx(1.25)
    _set_param(conn, "MIS_TAKEOFF_ALT", 1.0, M.MAV_PARAM_TYPE_REAL32)
    _set_param(conn, "COM_OBL_RC_ACT", 0, M.MAV_PARAM_TYPE_INT32)


def test_param_list_has_commander_params_controller_choice_and_gains(conn):
    conn.mav.param_request_list_send(conn.target_system, 1)
    seen: dict[str, object] = {}
    count = None
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and (count is None or len(seen) < count):
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is not None:
            seen[m.param_id] = m
            count = m.param_count
    assert count is not None and len(seen) == count
    for name in ("MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "CF_CONTROLLER", "CF_PID_XY_KP"):
        assert name in seen
    assert sorted(m.param_index for m in seen.values()) == list(range(count))
    assert struct.unpack("<i", struct.pack("<f", seen["CF_CONTROLLER"].param_value))[0] == 0  # pid


def test_mission_protocol_answers_count_zero_for_every_mission_type(conn):
    for mtype in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        conn.mav.mission_request_list_send(conn.target_system, 1, mtype)
        mc = wait_for(conn, lambda m, t=mtype: m.mission_type == t, "MISSION_COUNT", 3.0)
        assert mc is not None and mc.count == 0 and mc.target_system == 245


def test_unknown_command_is_unsupported_and_other_systems_commands_are_ignored(conn):
    assert command(conn, M.MAV_CMD_DO_SET_SERVO) == M.MAV_RESULT_UNSUPPORTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=99, timeout=0.6) is None
    assert not wait_for(conn, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "HEARTBEAT", 0.6)


def test_timesync_request_is_answered_with_vehicle_time(conn):
    conn.mav.timesync_send(0, 123456789)
    ts = wait_for(conn, lambda m: m.ts1 == 123456789 and m.tc1 != 0, "TIMESYNC", 3.0)
    att = wait_for(conn, lambda m: True, "ATTITUDE", 3.0)
    assert abs(ts.tc1 / 1e6 - att.time_boot_ms) < 2000  # ns vs ms of the same vehicle clock


def test_set_message_interval_changes_the_stream_rate_in_vehicle_time(conn):
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000) == M.MAV_RESULT_ACCEPTED
    conn.recv_match(type="ATTITUDE", blocking=True, timeout=1)
    stamps = []
    while len(stamps) < 8:
        m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=2)
        assert m is not None
        stamps.append(m.time_boot_ms)
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(95 <= g <= 105 for g in gaps), gaps  # 10 Hz of vehicle time
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000) == M.MAV_RESULT_UNSUPPORTED


def test_offboard_refused_without_setpoint_stream(conn):
    assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
    send_setpoint(conn, 0.0, 0.0, -1.0)
    time.sleep(1.5 / SPEED)  # older than COM_OF_LOSS_T (1 s of vehicle time)
    assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
    hb = wait_for(conn, lambda m: True, "HEARTBEAT", 3.0)
    assert mavutil.mode_string_v10(hb) == "LOITER"


def _modes_until(conn, predicate, timeout: float, state: dict):
    """Read messages, tracking vehicle time (ATTITUDE) and modes, until predicate(heartbeat) or timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=["HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"], blocking=True, timeout=0.5)
        if m is None or m.get_srcSystem() != conn.target_system:
            continue
        if m.get_type() == "ATTITUDE":
            state["t_ms"] = m.time_boot_ms
        elif m.get_type() == "LOCAL_POSITION_NED":
            state["pos"] = (m.x, m.y, m.z)
        elif m.get_srcComponent() == 1:
            state.setdefault("names", set()).add(mavutil.mode_string_v10(m))
            if predicate(m):
                return m
    return None


def test_flight_takeoff_offboard_failsafe_and_land_as_px4(conn):
    state: dict = {}
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 50_000) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED  # a retry: still armed, once
    # a client retrying NAV_TAKEOFF gets the same answer and one takeoff
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    assert _modes_until(conn, lambda m: m.custom_mode == Px4Mode.TAKEOFF.custom_mode, 3.0, state)
    assert _modes_until(conn, lambda m: m.custom_mode == Px4Mode.HOLD.custom_mode, 10.0, state)
    _modes_until(conn, lambda m: False, 1.0 / SPEED, state)
    assert state["pos"][2] == pytest.approx(-1.0, abs=0.05)  # 1 m up (z-up) is -1 m down (NED)
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_DENIED  # in the air

    send_setpoint(conn, 0.0, 0.0, -1.0, frame=M.MAV_FRAME_LOCAL_OFFSET_NED)  # unsupported frame: ignored, warned
    warn = wait_for(conn, lambda m: "frame" in m.text, "STATUSTEXT", 2.0)
    assert warn is not None and warn.severity == M.MAV_SEVERITY_WARNING
    assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
    target = (0.2, -0.3, -1.2)
    send_setpoint(conn, *target)
    assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 5.0 / SPEED
    while time.monotonic() < end:  # stream at 50 Hz of vehicle time
        send_setpoint(conn, *target)
        _modes_until(conn, lambda m: False, 0.02 / SPEED, state)
    # the stream stops: COM_OBL_RC_ACT 0 (Position) without RC lands, as PX4, within COM_OF_LOSS_T + 0.5 s
    t_stop = state["t_ms"]
    assert "OFFBOARD" in state["names"]
    assert math.dist(state["pos"], target) < 0.05
    hb = _modes_until(conn, lambda m: m.custom_mode != Px4Mode.OFFBOARD.custom_mode, 5.0, state)
    assert hb is not None and mavutil.mode_string_v10(hb) == "LAND"
    assert 0.95 <= (state["t_ms"] - t_stop) / 1000.0 <= 1.0 + 0.5
    # land again, through COMMAND_INT (a no-op while landing); disarmed COM_DISARM_LAND after touchdown
    conn.mav.command_int_send(conn.target_system, 1, 0, M.MAV_CMD_NAV_LAND, 0, 0, NAN, NAN, NAN, NAN, 0, 0, NAN)
    assert _modes_until(conn, lambda m: m.custom_mode == Px4Mode.LAND.custom_mode, 3.0, state)
    disarmed = _modes_until(conn, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 20.0, state)
    assert disarmed is not None and disarmed.system_status == M.MAV_STATE_STANDBY
    assert state["pos"][2] == pytest.approx(0.0, abs=0.02)
    assert {"LOITER", "TAKEOFF", "OFFBOARD", "LAND"} <= state["names"]
    assert command(conn, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 0) == M.MAV_RESULT_ACCEPTED


def test_every_do_set_mode_after_a_silent_takeoff_is_answered(instance):
    # issue 21 item 8: ARM, NAV_TAKEOFF, 4 s without a word from the client, then DO_SET_MODE: no ACK in 2 of 6 runs
    # (the client's socket had overflowed while it slept); now 100 of 100, some after further silences
    emu = start_emulator(instance)
    try:
        conn = connect(emu)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
        results = []
        for i in range(100):
            time.sleep(4.0 if i == 0 else 2.0 if i % 25 == 0 else 0.02)  # silences at 0, 25, 50, 75
            main, sub = (Px4Mode.OFFBOARD if i % 2 == 0 else Px4Mode.HOLD).value
            results.append(command(conn, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))  # once
        conn.close()
    finally:
        emu.stop()
    assert results.count(None) == 0, [i for i, r in enumerate(results) if r is None]
    assert set(results[0::2]) == {M.MAV_RESULT_TEMPORARILY_REJECTED}  # OFFBOARD without a setpoint stream
    assert set(results[1::2]) == {M.MAV_RESULT_ACCEPTED}
