"""The memory subsystem, port 4 (crazyflie-firmware crtp_mem.c, mem.c), with the memories the emulator has.

Channel 0 settings: command 1, the number of memories ([1, n]); command 2, one memory's details
([2, id, type, size u32, serial 8 bytes], the serial all zeros, as a memory without one is
reported). Channel 1 read ([id, addr u32, length] -> [id, addr u32, status, data]) and channel 2
write ([id, addr u32, data] -> [id, addr u32, status]): status 0, or EIO for an unknown id or a
range beyond the memory, as memRead/memWrite fail. An unknown settings command gets no answer.

The one memory is the high-level commander's trajectory memory (MEM_TYPE_TRAJ 0x12, 4096 bytes:
TRAJECTORY_MEMORY_SIZE), which cflib's TrajectoryMemory uploads Poly4D pieces into.
"""

from __future__ import annotations

import errno
import struct

from firmware_model.crtp.packet import PORT_MEM, Packet

SETTINGS_CH, READ_CH, WRITE_CH = 0, 1, 2
CMD_GET_NBR, CMD_GET_INFO = 1, 2
MEM_TYPE_TRAJ = 0x12
SERIAL_LENGTH = 8  # "the old library expects at least 8 bytes of serial number"
STATUS_OK = 0


class MemoryService:
    """Answers port-4 packets for a list of (type, buffer) memories, ids in list order."""

    def __init__(self, memories: list[tuple[int, bytearray]]) -> None:
        self.memories = memories
        self.writes = 0  # accepted write packets

    def handle(self, pk: Packet) -> list[Packet]:
        d = pk.data
        if pk.channel == SETTINGS_CH and d:
            if d[0] == CMD_GET_NBR:
                return [Packet(PORT_MEM, SETTINGS_CH, bytes((CMD_GET_NBR, len(self.memories))))]
            if d[0] == CMD_GET_INFO and len(d) >= 2 and d[1] < len(self.memories):
                kind, memory = self.memories[d[1]]
                body = bytes((CMD_GET_INFO, d[1], kind)) + struct.pack("<I", len(memory)) + bytes(SERIAL_LENGTH)
                return [Packet(PORT_MEM, SETTINGS_CH, body)]
            return []
        if pk.channel == READ_CH and len(d) >= 6:
            ident, addr, length = struct.unpack_from("<BIB", d)
            src = self._memory(ident)
            if src is None or addr + length > len(src):
                return [Packet(PORT_MEM, READ_CH, d[:5] + bytes((errno.EIO,)))]
            return [Packet(PORT_MEM, READ_CH, d[:5] + bytes((STATUS_OK,)) + bytes(src[addr:addr + length]))]
        if pk.channel == WRITE_CH and len(d) >= 5:
            ident, addr = struct.unpack_from("<BI", d)
            data = d[5:]
            dst = self._memory(ident)
            if dst is None or addr + len(data) > len(dst):
                return [Packet(PORT_MEM, WRITE_CH, d[:5] + bytes((errno.EIO,)))]
            dst[addr:addr + len(data)] = data
            self.writes += 1
            return [Packet(PORT_MEM, WRITE_CH, d[:5] + bytes((STATUS_OK,)))]
        return []

    def _memory(self, ident: int) -> bytearray | None:
        return self.memories[ident][1] if ident < len(self.memories) else None
