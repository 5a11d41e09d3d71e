"""CRTP packets: header byte and ports (crazyflie-firmware src/modules/interface/crtp.h).

Header byte = port << 4 | link bits (0b1100, set by the firmware on every packet it sends) | channel.
On cflib's udp:// wire a datagram is exactly one packet: the header byte, then 0..30 payload bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_DATA = 30  # CRTP_MAX_DATA_SIZE
PROTOCOL_VERSION = 12  # CRTP_PROTOCOL_VERSION, crtp.h (cflib's supervisor port needs >= 12)

PORT_CONSOLE = 0x00
PORT_PARAM = 0x02
PORT_SETPOINT = 0x03  # legacy roll/pitch/yaw-rate/thrust
PORT_MEM = 0x04
PORT_LOG = 0x05
PORT_LOCALIZATION = 0x06
PORT_SETPOINT_GENERIC = 0x07
PORT_SETPOINT_HL = 0x08
PORT_SUPERVISOR = 0x09
PORT_PLATFORM = 0x0D
PORT_LINK = 0x0F

_LINK_BITS = 0x0C  # the two reserved bits; CRTP_IS_NULL_PACKET tests header & 0xF3 == 0xF3


@dataclass(frozen=True)
class Packet:
    """One CRTP packet."""

    port: int  # 0..15
    channel: int  # 0..3
    data: bytes  # payload, <= MAX_DATA bytes

    def encode(self) -> bytes:
        """Return the datagram: header byte then payload."""
        return bytes(((self.port & 0x0F) << 4 | _LINK_BITS | (self.channel & 0x03),)) + self.data[:MAX_DATA]


def decode(datagram: bytes) -> Packet | None:
    """Return the packet in ``datagram``; None for an empty datagram or a null packet (port 15, channel 3)."""
    if not datagram:
        return None
    h = datagram[0]
    if h & 0xF3 == 0xF3:
        return None
    return Packet(h >> 4, h & 0x03, bytes(datagram[1:1 + MAX_DATA]))


def null_packet() -> bytes:
    """Return the datagram of a null packet (what the firmware sends when it has nothing else)."""
    return b"\xff"
