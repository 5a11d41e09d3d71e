"""MAVLink's own numbers, named once: results, states, the setpoint type_mask, command magic, component ids.

Values from MAVLink ``common.xml`` (MAV_RESULT, MAV_STATE, MAV_LANDED_STATE,
POSITION_TARGET_TYPEMASK, MAV_SYS_STATUS_SENSOR, MAV_COMPONENT, MAV_AUTOPILOT)
and PX4 where PX4 defines the value (the force-disarm magic). Both ends use
them: the emulated vehicle, the host and the mocap bridge. pymavlink's
generated constants are the same numbers; these exist so that modules which
do not load pymavlink (the commander, the host's session logic) name them
instead of writing digits.
"""

from __future__ import annotations

import enum
from typing import Any

# A pymavlink message object (MAVLink_message and its generated subclasses): pymavlink ships no types, so its
# messages are Any; this alias says which Any it is.
MavMessage = Any


class MavResult(enum.IntEnum):
    """MAV_RESULT: the answer in COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


def result_name(result: int) -> str:
    """Return ``MAV_RESULT_<NAME>`` of a COMMAND_ACK result (the number itself when unknown)."""
    try:
        return "MAV_RESULT_" + MavResult(result).name
    except ValueError:
        return f"MAV_RESULT_{result}"


MAV_RESULT_ACCEPTED = int(MavResult.ACCEPTED)
MAV_RESULT_TEMPORARILY_REJECTED = int(MavResult.TEMPORARILY_REJECTED)
MAV_RESULT_DENIED = int(MavResult.DENIED)
MAV_RESULT_UNSUPPORTED = int(MavResult.UNSUPPORTED)
MAV_RESULT_FAILED = int(MavResult.FAILED)
MAV_RESULT_IN_PROGRESS = int(MavResult.IN_PROGRESS)

# MAV_STATE (HEARTBEAT.system_status)
MAV_STATE_STANDBY = 3  # ready to arm
MAV_STATE_ACTIVE = 4  # armed / flying

# MAV_MODE_FLAG (HEARTBEAT.base_mode, MAV_CMD_DO_SET_MODE param1)
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

# MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)
LANDED_UNDEFINED = 0  # a vehicle without EXTENDED_SYS_STATE
LANDED_ON_GROUND = 1
LANDED_IN_AIR = 2
LANDED_TAKEOFF = 3
LANDED_LANDING = 4

# MAV_CMD numbers the host sends by number (the rest it takes from pymavlink)
MAV_CMD_NAV_TAKEOFF = 22

# MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air (PX4, MAVLink spec)
FORCE_DISARM_MAGIC = 21196

# MAV_SYS_STATUS_SENSOR bits (SYS_STATUS.onboard_control_sensors_*)
SENSOR_VISION_POSITION = 128

# SYS_STATUS battery fields' "not sent" values (MAVLink common.xml, SYS_STATUS): voltage_battery in mV
# (UINT16_MAX: unknown), battery_remaining in % (-1: unknown)
BATTERY_VOLTAGE_UNKNOWN = 0xFFFF
BATTERY_REMAINING_UNKNOWN = -1

# MAV_AUTOPILOT (HEARTBEAT.autopilot): what the vehicle says it runs; picks the host's dialect
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8  # not a flight controller (a GCS, a mocap companion)
MAV_AUTOPILOT_PX4 = 12

# MAV_COMPONENT and ground-station ids
AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
GCS_SYSID = 255  # QGroundControl/MAVProxy convention for the ground station
GCS_COMPID = 190  # MAV_COMP_ID_MISSIONPLANNER, as MAVProxy
MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY = 197

# POSITION_TARGET_TYPEMASK bits: a set bit means "ignore this field".
TYPEMASK_X_IGNORE = 1
TYPEMASK_Y_IGNORE = 2
TYPEMASK_Z_IGNORE = 4
TYPEMASK_VX_IGNORE = 8
TYPEMASK_VY_IGNORE = 16
TYPEMASK_VZ_IGNORE = 32
TYPEMASK_AX_IGNORE = 64
TYPEMASK_AY_IGNORE = 128
TYPEMASK_AZ_IGNORE = 256
TYPEMASK_FORCE_SET = 512
TYPEMASK_YAW_IGNORE = 1024
TYPEMASK_YAW_RATE_IGNORE = 2048
# Bit 12, unassigned in common.xml's POSITION_TARGET_TYPEMASK (PX4 once used bits 12-15 for takeoff/land/loiter/idle
# and dropped them): kickflight's "high-level goTo". The position is the goal, the yaw_rate field carries the goTo's
# duration in s (a goTo has no yaw rate); `hil gateway` sends it to the Crazyflie as a high-level go_to_2.
TYPEMASK_GOTO = 4096

MAV_FRAME_LOCAL_NED = 1  # MAV_FRAME: the frame of SET_POSITION_TARGET_LOCAL_NED the host sends

TYPEMASK_POS_BITS = TYPEMASK_X_IGNORE | TYPEMASK_Y_IGNORE | TYPEMASK_Z_IGNORE  # 7
TYPEMASK_VEL_BITS = TYPEMASK_VX_IGNORE | TYPEMASK_VY_IGNORE | TYPEMASK_VZ_IGNORE  # 56
TYPEMASK_ACC_BITS = TYPEMASK_AX_IGNORE | TYPEMASK_AY_IGNORE | TYPEMASK_AZ_IGNORE  # 448

# 2552, as MAVSDK's set_position_ned
TYPEMASK_POSITION = TYPEMASK_VEL_BITS | TYPEMASK_ACC_BITS | TYPEMASK_YAW_RATE_IGNORE
TYPEMASK_POSITION_VELOCITY = TYPEMASK_ACC_BITS | TYPEMASK_YAW_RATE_IGNORE  # 2496
TYPEMASK_POSITION_VELOCITY_ACCEL = TYPEMASK_YAW_RATE_IGNORE  # 2048, as MAVSDK's set_position_velocity_acceleration_ned

TYPEMASK_GOTO_POSITION = TYPEMASK_GOTO | TYPEMASK_POSITION  # 6648: goal position and yaw, duration in yaw_rate
assert TYPEMASK_POSITION == 2552 and TYPEMASK_POSITION_VELOCITY == 2496 and TYPEMASK_POSITION_VELOCITY_ACCEL == 2048
