"""The platform (port 13) and link (port 15) services as cflib's connection set-up meets them.

Link (crtpservice.c): channel 0 echo (the packet back; cflib's link statistics ping it), 1 source
(30 bytes, "Bitcraze Crazyflie" then zeros: cflib's test for protocol versioning), 2 sink.
Platform (platformservice.c): channel 1 version commands: protocol 0 (int32 CRTP_PROTOCOL_VERSION),
firmware 1 (the version tag string), device type name 2; channel 0 platform commands are echoed
(arming via this port is deprecated: the firmware answers [1, success, armed]).
The memory subsystem (port 4) is firmware_model.crtp.memory.
"""

from __future__ import annotations

import struct

from firmware_model.crtp.packet import MAX_DATA, PORT_LINK, PORT_PLATFORM, PROTOCOL_VERSION, Packet

ECHO_CH, SOURCE_CH, SINK_CH = 0, 1, 2
PLATFORM_CH, VERSION_CH = 0, 1
GET_PROTOCOL, GET_FIRMWARE, GET_DEVICE_TYPE = 0, 1, 2
ARM_SYSTEM = 1
# the crazyflie-firmware release whose behaviour is modelled, tagged as emulated
FIRMWARE_VERSION = "2026.08+kickflight"
DEVICE_TYPE_NAME = "Crazyflie 2.1"  # platform_cf2.c, deviceType CF21


def link(pk: Packet) -> list[Packet]:
    """Answer a port-15 packet."""
    if pk.channel == ECHO_CH:
        return [pk]
    if pk.channel == SOURCE_CH:
        return [Packet(PORT_LINK, SOURCE_CH, b"Bitcraze Crazyflie".ljust(MAX_DATA, b"\0"))]
    return []


def platform(pk: Packet, arm) -> list[Packet]:
    """Answer a port-13 packet; ``arm(do_arm) -> (success, armed)`` serves the deprecated arming command."""
    d = pk.data
    if not d:
        return []
    if pk.channel == VERSION_CH:
        if d[0] == GET_PROTOCOL:
            return [Packet(PORT_PLATFORM, VERSION_CH, bytes((GET_PROTOCOL,)) + struct.pack("<i", PROTOCOL_VERSION))]
        if d[0] in (GET_FIRMWARE, GET_DEVICE_TYPE):
            text = FIRMWARE_VERSION if d[0] == GET_FIRMWARE else DEVICE_TYPE_NAME
            return [Packet(PORT_PLATFORM, VERSION_CH, bytes((d[0],)) + text.encode("ascii")[:MAX_DATA - 1])]
        return []
    if pk.channel == PLATFORM_CH:
        if d[0] == ARM_SYSTEM:
            ok, armed = arm(bool(d[1])) if len(d) >= 2 else (False, arm(None)[1])
            return [Packet(PORT_PLATFORM, PLATFORM_CH, bytes((ARM_SYSTEM, int(ok), int(armed))))]
        return [pk]
    return []
