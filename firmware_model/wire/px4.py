"""PX4's custom modes, owned in one place (MAVLink's own numbers, the type_mask included, are ``wire.mavlink``).

Both sides import this: the emulated vehicle (to encode what it is doing) and
the host (to request modes and read heartbeats). Values from PX4's
``px4_custom_mode.h`` and MAVLink's ``POSITION_TARGET_TYPEMASK``.
"""

from __future__ import annotations

import enum


class MainMode(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE_* (px4_custom_mode.h)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO_* (px4_custom_mode.h)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


class PosctlSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_POSCTL_* (px4_custom_mode.h)."""

    POSCTL = 0
    ORBIT = 1


class Px4Mode(enum.Enum):
    """The PX4 flight modes kickflight uses, with (main, sub) as their value."""

    POSCTL = (MainMode.POSCTL, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    MISSION = (MainMode.AUTO, AutoSubMode.MISSION)  # flies the uploaded mission (firmware_model.px4.mission)
    HOLD = (MainMode.AUTO, AutoSubMode.LOITER)  # PX4 calls it AUTO.LOITER, QGC "Hold"
    LAND = (MainMode.AUTO, AutoSubMode.LAND)
    RTL = (MainMode.AUTO, AutoSubMode.RTL)  # Return: home at RTL_RETURN_ALT, then land (firmware_model.px4.rtl)
    ORBIT = (MainMode.POSCTL, PosctlSubMode.ORBIT)  # NAVIGATION_STATE_ORBIT (MAV_CMD_DO_ORBIT)

    @property
    def custom_mode(self) -> int:
        """Return HEARTBEAT.custom_mode: main << 16 | sub << 24."""
        main, sub = self.value
        return (int(main) << 16) | (int(sub) << 24)

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> "Px4Mode | None":
        """Return the mode a HEARTBEAT.custom_mode encodes, or None if it is not one of ours."""
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        for mode in cls:
            m, s = mode.value
            if int(m) == main and (int(s) == sub or (int(m) != MainMode.AUTO and sub == 0)):
                return mode
        return None

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> "Px4Mode | None":
        """Return the mode of MAV_CMD_DO_SET_MODE's param2/param3, or None if unsupported."""
        return cls.from_custom_mode((int(main) << 16) | (int(sub) << 24))
