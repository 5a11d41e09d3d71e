"""The logic behind goto (DO_REPOSITION), DO_ORBIT, position-mode sticks and refused parameter writes, on the
socket-free vehicle core and its handlers (no process, no socket: MAVLink frames go through byte buffers)."""

from __future__ import annotations

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4 import orbit, reposition, telemetry  # noqa: E402
from firmware_model.px4.commander import Estimate  # noqa: E402
from firmware_model.px4.core import CoreConfig, VehicleCore  # noqa: E402
from firmware_model.px4.geo import PX4_SITL_HOME, reproject  # noqa: E402
from firmware_model.px4.geofence import FenceBox  # noqa: E402
from firmware_model.px4.handlers import MessageHandler  # noqa: E402
from firmware_model.px4.manual_control import FENCE_MARGIN_M, PositionMode, Sticks, expo_deadzone  # noqa: E402
from firmware_model.px4.params import MAV_PARAM_TYPE_REAL32  # noqa: E402

pytestmark = pytest.mark.unit

M = mavlink2
ROOM = FenceBox((-1.0, -1.0, 0.2), (1.0, 1.0, 2.0))


class _Out:
    """A link's MAVLink encoder writing into a byte buffer, decoded back on demand."""

    def __init__(self, sysid: int) -> None:
        self.buf = bytearray()
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=1)

    def write(self, data: bytes) -> None:
        self.buf.extend(data)

    def messages(self) -> list:
        parser = M.MAVLink(None)
        out = parser.parse_buffer(bytes(self.buf)) or []
        self.buf.clear()
        return out


class _Links:
    def __init__(self, sysid: int) -> None:
        self.links = [_Out(sysid)]
        self.schedules: list = []


def _from_client(build) -> mavlink2.MAVLink_message:
    """Return the message ``build(client_mav)`` encodes, as the vehicle's parser receives it (header included)."""
    sink = _Out(245)
    sink.mav.srcComponent = 190
    sink.mav.send(build(sink.mav))
    (msg,) = sink.messages()
    return msg


@pytest.fixture(scope="module")
def core():
    return VehicleCore(CoreConfig(fence=ROOM))


def _handler(core):
    links = _Links(core.sysid)
    return MessageHandler(core, links), links.links[0]


def test_param_set_out_of_range_gets_param_error_then_the_value_in_force(core):
    handler, link = _handler(core)
    before = core.params.get("MPC_XY_CRUISE")
    msg = _from_client(lambda m: m.param_set_encode(core.sysid, 1, b"MPC_XY_CRUISE", 100.0, MAV_PARAM_TYPE_REAL32))
    handler.handle(link, msg)
    got = [m for m in link.messages() if m.get_type() in ("PARAM_ERROR", "PARAM_VALUE")]
    assert [m.get_type() for m in got] == ["PARAM_ERROR", "PARAM_VALUE"]  # MAVSDK finishes on the first
    assert got[0].error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE and got[0].param_id == "MPC_XY_CRUISE"
    assert (got[0].target_system, got[0].target_component) == (245, 190)
    assert got[1].param_value == pytest.approx(before) and core.params.get("MPC_XY_CRUISE") == before


def test_param_set_and_read_of_an_unknown_name_or_index_get_does_not_exist(core):
    handler, link = _handler(core)
    handler.handle(link, _from_client(lambda m: m.param_set_encode(core.sysid, 1, b"NO_SUCH", 1.0, 9)))
    handler.handle(link, _from_client(lambda m: m.param_request_read_encode(core.sysid, 1, b"NO_SUCH_EITHER", -1)))
    handler.handle(link, _from_client(lambda m: m.param_request_read_encode(core.sysid, 1, b"", len(core.params))))
    errors = [(m.param_id, m.param_index, m.error) for m in link.messages() if m.get_type() == "PARAM_ERROR"]
    missing = M.MAV_PARAM_ERROR_DOES_NOT_EXIST
    assert errors == [("NO_SUCH", -1, missing), ("NO_SUCH_EITHER", -1, missing), ("", len(core.params), missing)]


def test_mavsdk_action_parameters_exist_with_units_and_bounds(core):
    for name in ("RTL_RETURN_ALT", "MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "MPC_VEL_MANUAL", "SYS_HAS_MAG"):
        p = core.params.by_name(name)
        assert p is not None and p.description and p.min <= p.value <= p.max, name
    assert core.params.by_name("MPC_VEL_MANUAL").value == 10.0  # PX4's default
    assert core.params.by_name("MPC_Z_VEL_MAX_UP").value == 3.0 and core.params.by_name("MPC_Z_VEL_MAX_DN").value == 1.5


def test_sys_status_reports_the_compass_present_and_healthy(core):
    _, link = _handler(core)
    telemetry.send(link.mav, M.MAVLINK_MSG_ID_SYS_STATUS, core.snapshot())
    (st,) = link.messages()
    mag = M.MAV_SYS_STATUS_SENSOR_3D_MAG
    assert st.onboard_control_sensors_present & mag and st.onboard_control_sensors_health & mag


def test_manual_control_axes_read_as_px4_reads_them():
    st = Sticks()
    st.update(1000, -500, 500, 250, t=1.0)
    assert (st.pitch, st.roll, st.throttle, st.yaw) == (1.0, -0.5, 0.0, 0.25)  # z 500 is throttle centred
    st.update(32767, 0, 1000, 0, t=2.0)  # INT16_MAX: axis not used
    assert st.pitch == 0.0 and st.throttle == 1.0
    assert st.live(2.4, 0.5) and not st.live(2.6, 0.5)


def test_expo_deadzone_is_px4s():
    assert expo_deadzone(0.05, 0.6, 0.1) == 0.0
    assert expo_deadzone(1.0, 0.6, 0.1) == pytest.approx(1.0)
    d = (0.55 - 0.1) / 0.9
    assert expo_deadzone(-0.55, 0.6, 0.1) == pytest.approx(-(0.4 * d + 0.6 * d**3))


def test_position_mode_sticks_stop_the_setpoint_inside_the_fence(core):
    sticks = Sticks()
    est = Estimate((0.9, 0.0, 1.8), (0.0, 0.0, 0.0), math.pi / 2, True)  # heading north, near the wall and ceiling
    task = PositionMode(sticks, core.params.get, core.fence.clamp, lambda: 10.0, est)
    for _ in range(200):
        sticks.update(0, 1000, 1000, 0, t=10.0)  # full right (east) and full up
        target = task.target(0.0, 0.005, est, False)
    assert target.pos[0] == pytest.approx(1.0 - FENCE_MARGIN_M)  # clamped at the east wall's margin
    assert target.pos[2] == pytest.approx(2.0 - FENCE_MARGIN_M)  # and below the ceiling
    assert target.pos[1] == pytest.approx(0.0)  # right of north is east only


def test_position_mode_stick_velocity_follows_the_heading(core):
    sticks = Sticks()
    sticks.update(1000, 0, 500, 0, t=0.0)
    east = Estimate((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, True)
    vel, _ = PositionMode(sticks, core.params.get, core.fence.clamp, lambda: 0.1, east).velocity()
    assert vel == pytest.approx((10.0, 0.0, 0.0))  # full forward is MPC_VEL_MANUAL along the heading (x, east)
    stale, _ = PositionMode(sticks, core.params.get, core.fence.clamp, lambda: 1.0, east).velocity()
    assert stale == (0.0, 0.0, 0.0)  # older than COM_RC_LOSS_T: no stick


def test_reposition_target_comes_back_through_px4s_projection(core):
    lat, lon = reproject(PX4_SITL_HOME, -0.3, 0.5)  # north -0.3, east 0.5
    amsl = (0.0, 1.0, 0.0, math.nan, lat * 1e7, lon * 1e7, PX4_SITL_HOME.alt_m + 1.2)
    goal = reposition.lab_target(reposition.parse(amsl, 5), PX4_SITL_HOME, core.home, (0.0, 0.0, 1.0))
    assert goal == pytest.approx((0.5, -0.3, 1.2), abs=1e-6)  # lab frame: x east, y north, z up
    rel = (0.0, 1.0, 0.0, math.nan, lat * 1e7, lon * 1e7, 1.2)  # MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    goal = reposition.lab_target(reposition.parse(rel, 6), PX4_SITL_HOME, core.home, (0.0, 0.0, 1.0))
    assert goal[2] == pytest.approx(core.home[2] + 1.2)
    keep = (0.0, 1.0, 0.0, math.nan, math.nan, math.nan, math.nan)  # COMMAND_LONG, all NaN: stay
    assert reposition.lab_target(reposition.parse(keep, None), PX4_SITL_HOME, core.home, (0.1, 0.2, 1.0)) == (
        0.1, 0.2, 1.0)


def test_reposition_without_the_change_mode_flag_is_unsupported_as_px4(core):
    assert reposition.execute(core, (0.0, 0.0, 0.0, math.nan, 0.0, 0.0, 0.0), 5) == M.MAV_RESULT_UNSUPPORTED


def test_straight_line_arrives_on_the_goal_at_cruise_speed():
    line = reposition.StraightLine((0.0, 0.0, 1.0), (1.0, 0.0, 1.0), 0.5, 0.5, 0.4)
    pos, vel = line.step(0.1)
    assert vel == pytest.approx((0.5, 0.0, 0.0)) and pos == pytest.approx((0.05, 0.0, 1.0))
    for _ in range(200):
        pos, vel = line.step(0.05)
    assert pos == (1.0, 0.0, 1.0) and vel == (0.0, 0.0, 0.0)


def _plan(core, radius, speed, north=0.0, east=0.0):
    lat, lon = reproject(PX4_SITL_HOME, north, east)
    est = Estimate((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, True)
    return orbit.plan(core, (radius, speed, 0.0, math.nan, lat * 1e7, lon * 1e7, PX4_SITL_HOME.alt_m + 1.0), 5, est)


def test_orbit_setpoint_waits_for_a_vehicle_slower_than_the_asked_speed(core):
    est = Estimate((0.5, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, True)  # on the circle's east point, not moving
    task = orbit.Orbit((0.0, 0.0, 1.0), 0.5, 0.4, orbit.YAW_INITIAL, est, 0.5)
    for _ in range(400):  # 2 s: a free setpoint would go 0.8 m round
        target = task.target(0.0, 0.005, est, False)
    lead = math.dist(target.pos, est.pos)
    assert 0.45 < lead <= 0.5  # LEASH_M ahead along the circle, on it
    assert math.hypot(target.pos[0], target.pos[1]) == pytest.approx(0.5)


def test_orbit_refused_when_any_of_the_circle_leaves_the_fence(core):
    assert isinstance(_plan(core, 0.5, 0.5), orbit.Orbit)
    why = _plan(core, 0.5, 0.5, east=0.6)  # centre 0.6 m east: the circle reaches 1.1 m
    assert isinstance(why, str) and "geofence" in why and "x = 1.10" in why


def test_orbit_speed_limits_and_direction_are_px4s(core):
    assert "MPC_XY_VEL_MAX" in _plan(core, 0.5, 12.0)  # not below MPC_XY_VEL_MAX (12 m/s, PX4's)
    assert "MPC_ACC_HOR" in _plan(core, 0.2, 0.9)  # 0.81 / 0.2 = 4 m/s^2 > 3
    ccw = _plan(core, -0.5, 0.5)
    assert isinstance(ccw, orbit.Orbit) and ccw.status().radius_m == -0.5  # negative radius: counter-clockwise
