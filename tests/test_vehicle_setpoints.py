"""SET_POSITION_TARGET_LOCAL_NED as PX4 reads it, and the controller switch, on an in-process vehicle (no loop)."""

from __future__ import annotations

import math
import os

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink (see test_vehicle_signing)
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4.vehicle import Vehicle, VehicleConfig  # noqa: E402
from firmware_model.wire.mavlink import TYPEMASK_POSITION, TYPEMASK_POSITION_VELOCITY_ACCEL  # noqa: E402

pytestmark = pytest.mark.integration

M = mavlink2


@pytest.fixture(scope="module")
def vehicle(module_instance):
    v = Vehicle(VehicleConfig(instance=module_instance))
    v.announce()
    yield v
    v.close()


def _sp(v, mask, frame=M.MAV_FRAME_LOCAL_NED, pos=(1.0, 2.0, -1.5), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0),
        yaw=0.0, sysid=None):
    msg = M.MAVLink_set_position_target_local_ned_message(0, sysid or v.config.sysid, 1, frame, mask, *pos, *vel, *acc, yaw, 0.0)
    v.core.commander._sp = None
    v.handler._warned.clear()
    v.handler.handle(v.links[0], msg)
    return v.core.commander._sp


def test_local_ned_position_and_yaw_arrive_in_the_lab_frame(vehicle):
    sp = _sp(vehicle, TYPEMASK_POSITION, yaw=0.0)
    assert sp.pos == (2.0, 1.0, 1.5) and sp.vel is None and sp.acc is None  # (y, x, -z) of NED
    assert sp.yaw == pytest.approx(math.pi / 2)  # facing north is facing +y in the lab


def test_feedforward_and_ignored_yaw(vehicle):
    sp = _sp(vehicle, TYPEMASK_POSITION_VELOCITY_ACCEL | 1024, vel=(0.1, 0.2, -0.3), acc=(0.0, 1.0, 0.0))
    assert sp.vel == pytest.approx((0.2, 0.1, 0.3)) and sp.acc == pytest.approx((1.0, 0.0, 0.0)) and sp.yaw is None


def test_body_ned_rotates_velocity_by_the_heading_but_not_position(vehicle):
    # the vehicle faces lab +x (yaw 0 z-up) = east in NED: "forward" 1 m/s is east, lab +x
    sp = _sp(vehicle, TYPEMASK_POSITION_VELOCITY_ACCEL | 1024, frame=M.MAV_FRAME_BODY_NED, vel=(1.0, 0.0, 0.0))
    assert sp.vel == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
    assert sp.pos == (2.0, 1.0, 1.5)  # MAVLink: BODY_NED positions are LOCAL_NED


@pytest.mark.parametrize("mask, frame", [
    (TYPEMASK_POSITION | 512, M.MAV_FRAME_LOCAL_NED),  # force
    (TYPEMASK_POSITION, M.MAV_FRAME_LOCAL_OFFSET_NED),
    (TYPEMASK_POSITION, M.MAV_FRAME_GLOBAL),
    (TYPEMASK_POSITION | 1, M.MAV_FRAME_LOCAL_NED),  # x ignored, y and z not: a partial vector
])
def test_unsupported_setpoints_are_ignored(vehicle, mask, frame):
    assert _sp(vehicle, mask, frame=frame) is None


def test_setpoints_for_another_system_are_ignored(vehicle):
    assert _sp(vehicle, TYPEMASK_POSITION, sysid=99) is None


def test_controller_switch_rebuilds_the_simulator_and_takes_over_in_flight(vehicle):
    params = vehicle.core.params
    names = [params.by_index(i).name for i in range(len(params))]
    assert any(n.startswith("CF_MEL") for n in names) and any(n.startswith("CF_LEE") for n in names)
    t0 = vehicle.t
    assert params.set("CF_CONTROLLER", 1) is None and vehicle.core.stack.controller == "mellinger"
    assert [params.by_index(i).name for i in range(len(params))] == names  # a stable list for ground stations
    assert vehicle.t == t0  # the vehicle clock runs on across the rebuild
    stack = vehicle.core.stack
    stack.sim.reset(pos=(0.0, 0.0, 1.0), flying=True)  # hovering
    stack.sim.step(200)
    before, t1 = stack.sim.state(), vehicle.t
    assert params.set("CF_CONTROLLER", 2) is None and stack.controller == "lee"  # in flight, like stabilizer.controller
    after = stack.sim.state()
    assert stack.sim.armed and after.pos == before.pos and after.vel == before.vel and vehicle.t == t1
    stack.sim.disarm()
    assert params.set("CF_CONTROLLER", 0) is None and vehicle.core.stack.controller == "pid"


def test_gain_parameters_reach_the_active_controller_and_survive_a_switch(vehicle):
    params = vehicle.core.params
    default = vehicle.core.stack.sim.gains()["CF_PID_XY_KP"]
    assert params.set("CF_PID_XY_KP", default + 1.0) is None
    assert vehicle.core.stack.sim.gains()["CF_PID_XY_KP"] == default + 1.0
    params.set("CF_CONTROLLER", 2)
    params.set("CF_CONTROLLER", 0)
    assert vehicle.core.stack.sim.gains()["CF_PID_XY_KP"] == default + 1.0  # kept across the rebuild
    assert params.set("CF_PID_XY_KP", math.inf) == "must be finite"
    params.set("CF_PID_XY_KP", default)
