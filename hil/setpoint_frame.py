"""The host's setpoint on the wire: SET_POSITION_TARGET_LOCAL_NED from a z-up lab setpoint, written at its deadline.

Position only, the type_mask is 2552 (as MAVSDK's set_position_ned); with
velocity and acceleration, 2048 (position + velocity + acceleration, which PX4
and the emulator treat as feedforward). Frames: ``firmware_model.wire.frames``.
``DeadlineGate`` stands in for pymavlink's link file during one send, so that
pymavlink packs the frame ahead and its write waits for the deadline
(``MavlinkClient.send(msg, at=...)``).
"""

from __future__ import annotations

from typing import Any, Callable

from firmware_model.wire import frames, mavlink
from hil.vehicle import Vec3


def setpoint_message(mav: Any, target_system: int, pos: Vec3, vel: Vec3 | None, acc: Vec3 | None, yaw: float,
                     time_boot_ms: int) -> Any:
    """Return the pymavlink message for a setpoint (m, m/s, m/s^2, rad; z-up lab frame) encoded by ``mav``."""
    n, e, d = frames.zup_to_ned(*pos)
    if vel is not None and acc is not None:
        mask = mavlink.TYPEMASK_POSITION_VELOCITY_ACCEL
        vn, ve, vd = frames.zup_to_ned(*vel)
        an, ae, ad = frames.zup_to_ned(*acc)
    else:
        mask = mavlink.TYPEMASK_POSITION
        vn = ve = vd = an = ae = ad = 0.0
    return mav.set_position_target_local_ned_encode(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, mavlink.AUTOPILOT_COMPID, mavlink.MAV_FRAME_LOCAL_NED, mask,
        n, e, d, vn, ve, vd, an, ae, ad, frames.yaw_zup_to_ned(yaw), 0.0)


class WaitStopped(Exception):
    """A frame's deadline wait returned None: the packed frame is not written."""


class DeadlineGate:
    """A link file whose write waits for the frame's deadline (``at()``) first; None raises WaitStopped."""

    def __init__(self, file: Any, at: Callable[[], float | None]) -> None:
        self.file, self.at = file, at
        self.deadline: float | None = None

    def write(self, buf: bytes) -> Any:
        self.deadline = self.at()
        if self.deadline is None:
            raise WaitStopped
        return self.file.write(buf)
