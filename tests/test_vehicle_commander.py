"""The PX4 commander state machine and parameter encoding, without sockets (fast, exhaustive)."""

from __future__ import annotations

import math
import struct

import pytest

from firmware_model.px4.commander import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    Commander,
    Estimate,
    OffboardSetpoint,
)
from firmware_model.px4.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, decode, encode
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.unit

PARAMS = {"MIS_TAKEOFF_ALT": 1.0, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "COM_DISARM_LAND": 2.0,
          "COM_DISARM_PRFLT": 10.0}
ON_FLOOR = Estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True)


def _cmd(**overrides) -> Commander:
    values = dict(PARAMS, **overrides)
    return Commander(values.__getitem__, (0.0, 0.0, 0.0))


def _sp(t: float, pos=(0.0, 0.0, 1.0)) -> OffboardSetpoint:
    return OffboardSetpoint(t, pos, None, None, None, None)


@pytest.mark.parametrize("value", [0, 1, 4, 5, -1, 2**31 - 1, 21196])
def test_int_params_travel_bytewise_in_the_float(value):
    wire = encode(value, MAV_PARAM_TYPE_INT32)
    assert struct.pack("<f", wire) == struct.pack("<i", value)
    assert decode(wire, MAV_PARAM_TYPE_INT32) == value
    assert decode(encode(1.25, MAV_PARAM_TYPE_REAL32), MAV_PARAM_TYPE_REAL32) == 1.25


def test_arming_needs_an_estimate_and_the_floor():
    c = _cmd()
    c.update(0.0, Estimate((0, 0, 0), (0, 0, 0), 0.0, False), True)
    assert c.arm(0.0) == MAV_RESULT_TEMPORARILY_REJECTED and not c.armed
    c.update(0.1, ON_FLOOR, True)
    assert c.arm(0.1) == MAV_RESULT_ACCEPTED and c.arm(0.2) == MAV_RESULT_ACCEPTED and c.armed


def test_offboard_needs_a_live_stream_and_an_estimate():
    c = _cmd()
    c.update(0.0, ON_FLOOR, True)
    assert c.set_mode(Px4Mode.OFFBOARD, 0.0) == MAV_RESULT_TEMPORARILY_REJECTED
    c.offboard_setpoint(_sp(0.0))
    assert c.set_mode(Px4Mode.OFFBOARD, 1.01) == MAV_RESULT_TEMPORARILY_REJECTED  # older than COM_OF_LOSS_T
    c.offboard_setpoint(_sp(1.0))
    c.update(1.0, Estimate((0, 0, 0), (0, 0, 0), 0.0, False), True)
    assert c.set_mode(Px4Mode.OFFBOARD, 1.0) == MAV_RESULT_TEMPORARILY_REJECTED  # no position estimate
    c.update(1.0, ON_FLOOR, True)
    assert c.set_mode(Px4Mode.OFFBOARD, 1.0) == MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("action, rc, mode", [
    (0, False, Px4Mode.LAND),  # PX4's default without RC lands (issue 14: the emulator held instead)
    (0, True, Px4Mode.POSCTL), (4, False, Px4Mode.LAND), (5, False, Px4Mode.HOLD),
])
def test_offboard_loss_triggers_com_obl_rc_act(action, rc, mode):
    c = _cmd(COM_OBL_RC_ACT=float(action))
    c.rc = rc
    c.update(0.0, ON_FLOOR, True)
    c.arm(0.0)
    c.offboard_setpoint(_sp(0.0))
    assert c.set_mode(Px4Mode.OFFBOARD, 0.0) == MAV_RESULT_ACCEPTED
    air = Estimate((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), 0.0, True)
    t = 0.0
    while c.mode is Px4Mode.OFFBOARD and t < 3.0:
        t += 0.005
        c.update(t, air, False)
    assert c.mode is mode and c.failsafe == "offboard lost"
    assert 1.0 < t <= 1.0 + 0.01


def test_takeoff_climbs_to_mis_takeoff_alt_then_holds_and_land_disarms_after_com_disarm_land():
    c = _cmd(MIS_TAKEOFF_ALT=1.5)
    c.update(0.0, ON_FLOOR, True)
    assert c.takeoff(math.nan) == MAV_RESULT_DENIED  # not armed
    c.arm(0.0)
    assert c.takeoff(math.nan) == MAV_RESULT_ACCEPTED and c.mode is Px4Mode.TAKEOFF
    z, t = 0.0, 0.0
    while c.mode is Px4Mode.TAKEOFF and t < 20.0:  # the vehicle follows the climb setpoint exactly
        t += 0.005
        target = c.update(t, Estimate((0.0, 0.0, z), (0.0, 0.0, 0.0), 0.0, True), z <= 0.0)
        z = target.pos[2]
    assert c.mode is Px4Mode.HOLD and z == pytest.approx(1.5, abs=0.05)
    assert c.disarm(force=False) == MAV_RESULT_DENIED  # in the air
    assert c.land() == MAV_RESULT_ACCEPTED and c.mode is Px4Mode.LAND
    c.update(t + 0.1, Estimate((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, True), True)  # touchdown
    c.update(t + 2.0, ON_FLOOR, True)
    assert c.armed
    c.update(t + 2.2, ON_FLOOR, True)
    assert not c.armed


def test_armed_but_never_flown_disarms_after_com_disarm_prflt():
    c = _cmd()
    c.update(0.0, ON_FLOOR, True)
    c.arm(0.0)
    assert c.update(9.9, ON_FLOOR, True).idle and c.armed
    assert c.update(10.0, ON_FLOOR, True) is None and not c.armed


def test_yaw_is_kept_on_the_floor_and_slewed_in_the_air():
    c = _cmd()
    c.update(0.0, ON_FLOOR, True)
    c.arm(0.0)
    c.offboard_setpoint(OffboardSetpoint(0.0, (0.0, 0.0, 1.0), None, None, math.pi / 2, None))
    c.set_mode(Px4Mode.OFFBOARD, 0.0)
    assert c.update(0.005, ON_FLOOR, True).yaw == 0.0
    air = Estimate((0.0, 0.0, 0.5), (0.0, 0.0, 0.0), 0.0, True)
    c.offboard_setpoint(OffboardSetpoint(0.01, (0.0, 0.0, 1.0), None, None, math.pi / 2, None))
    target = c.update(0.105, air, False)
    assert 0.0 < target.yaw < math.pi / 2  # on its way, at MC_YAWRATE_MAX


def test_armed_in_land_without_flying_waits_the_preflight_timeout_and_says_so():
    # PX4's checkForAutoDisarm: COM_DISARM_LAND only after a takeoff; armed and never flown it is COM_DISARM_PRFLT
    c = _cmd()
    c.update(0.0, ON_FLOOR, True)
    assert c.set_mode(Px4Mode.LAND, 0.0) == MAV_RESULT_ACCEPTED
    assert c.arm(0.0) == MAV_RESULT_ACCEPTED
    for k in range(1, 96):  # 9.5 s on the floor: past COM_DISARM_LAND (2 s), not COM_DISARM_PRFLT (10 s)
        c.update(0.1 * k, ON_FLOOR, True)
    assert c.armed
    c.update(10.05, ON_FLOOR, True)
    assert not c.armed
    assert any("COM_DISARM_PRFLT" in text for _, text in c.messages)
