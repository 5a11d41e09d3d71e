"""The localization service, port 6 (crazyflie-firmware crtp_localization_service.c, .h).

Channel 0 external position (3 float m). Channel 1 generic, first byte the type: emergency stop 3,
emergency-stop watchdog 4, external pose 8 (x, y, z, qx, qy, qz, qw floats: cflib's send_extpose),
external pose packed 9 (items of id u8, x, y, z int16 mm, compressed quaternion u32; only the item
whose id is ours is used). Channel 2 external position packed (id u8, x, y, z int16 mm). The last
external pose is what log group locSrv shows.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from firmware_model.crtp.commander import quat_decompress
from firmware_model.crtp.packet import Packet

EXT_POSITION_CH, GENERIC_CH, EXT_POSITION_PACKED_CH = 0, 1, 2
EMERGENCY_STOP, EMERGENCY_STOP_WATCHDOG, EXT_POSE, EXT_POSE_PACKED = 3, 4, 8, 9


@dataclass(frozen=True)
class ExternalPose:
    """One external measurement (lab frame z up, m; quaternion x, y, z, w or None for position only)."""

    t: float
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] | None


class Localization:
    """Decodes port-6 packets; ``my_id`` is the last byte of the radio address (E7E7E7E7E7 -> 0xE7)."""

    def __init__(self, my_id: int = 0xE7) -> None:
        self.my_id = my_id
        self.last: ExternalPose | None = None
        self.received = 0

    def handle(self, pk: Packet, t: float) -> tuple[ExternalPose | None, str | None]:
        """Return (a new pose for the estimator, or None; 'estop' / 'estop_watchdog' or None)."""
        d = pk.data
        pose = None
        try:
            if pk.channel == EXT_POSITION_CH and len(d) >= 12:
                pose = ExternalPose(t, struct.unpack_from("<fff", d), None)
            elif pk.channel == EXT_POSITION_PACKED_CH:
                for i in range(0, len(d) - 6, 7):
                    ident, x, y, z = struct.unpack_from("<Bhhh", d, i)
                    if ident == self.my_id:
                        pose = ExternalPose(t, (x / 1000.0, y / 1000.0, z / 1000.0), None)
            elif pk.channel == GENERIC_CH and d:
                if d[0] == EMERGENCY_STOP:
                    return None, "estop"
                if d[0] == EMERGENCY_STOP_WATCHDOG:
                    return None, "estop_watchdog"
                if d[0] == EXT_POSE and len(d) >= 29:
                    v = struct.unpack_from("<7f", d, 1)
                    pose = ExternalPose(t, v[0:3], v[3:7])
                elif d[0] == EXT_POSE_PACKED:
                    for i in range(1, len(d) - 10, 11):
                        ident, x, y, z, q = struct.unpack_from("<BhhhI", d, i)
                        if ident == self.my_id:
                            pose = ExternalPose(t, (x / 1000.0, y / 1000.0, z / 1000.0), quat_decompress(q))
        except struct.error:
            return None, None
        if pose is not None and not all(math.isfinite(c) for c in pose.pos + (pose.quat or ())):
            pose = None
        if pose is not None:
            self.last = pose
            self.received += 1
        return pose, None
