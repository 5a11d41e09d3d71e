"""PX4 custom-mode encoding (firmware_model.wire.px4) and type_mask constants (firmware_model.wire.mavlink) against PX4 and pymavlink."""

import os

os.environ.setdefault("MAVLINK20", "1")

import pytest
from pymavlink import mavutil

from firmware_model.wire import mavlink, px4

pytestmark = pytest.mark.unit


@pytest.mark.parametrize(
    "mode, main, sub, name",
    [
        (px4.Px4Mode.POSCTL, 3, 0, "POSCTL"),
        (px4.Px4Mode.OFFBOARD, 6, 0, "OFFBOARD"),
        (px4.Px4Mode.TAKEOFF, 4, 2, "TAKEOFF"),
        (px4.Px4Mode.HOLD, 4, 3, "LOITER"),
        (px4.Px4Mode.LAND, 4, 6, "LAND"),
    ],
)
def test_custom_mode_matches_px4_and_pymavlink_names(mode, main, sub, name):
    assert mode.custom_mode == (main << 16) | (sub << 24)
    assert px4.Px4Mode.from_custom_mode(mode.custom_mode) is mode
    assert px4.Px4Mode.from_main_sub(main, sub) is mode
    # pymavlink's PX4 table is what MAVProxy prints
    hb = mavutil.mavlink.MAVLink_heartbeat_message(
        mavutil.mavlink.MAV_TYPE_QUADROTOR,
        mavutil.mavlink.MAV_AUTOPILOT_PX4,
        mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        mode.custom_mode,
        mavutil.mavlink.MAV_STATE_STANDBY,
        3,
    )
    assert mavutil.mode_string_v10(hb) == name


def test_unknown_custom_mode_is_none():
    assert px4.Px4Mode.from_custom_mode((9 << 16)) is None
    assert px4.Px4Mode.from_main_sub(4, 9) is None


def test_mavsdk_type_masks():
    assert mavlink.TYPEMASK_POSITION == 2552
    assert mavlink.TYPEMASK_POSITION_VELOCITY == 2496
    assert mavlink.TYPEMASK_POSITION_VELOCITY_ACCEL == 2048
