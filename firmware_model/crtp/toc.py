"""The table of contents shared by the param and log services (param_logic.c, log.c: TOC v2).

Records are laid out as the firmware's linker section holds them: per group a start record (type
0x80 | 1, the group name), its variables, a stop record (type 0x80, ``stop_<group>``). The CRC is the
firmware's: for each record, crc = crc32(crc as 4 little-endian bytes + type byte + name bytes),
chained from 0; cflib keys its TOC cache on it. Variable ids count variables only, in order.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

CMD_GET_ITEM_V2 = 2  # param_logic.c / log.c
CMD_GET_INFO_V2 = 3
TOC_CHANNEL = 0
_GROUP_START = 0x81  # PARAM_GROUP | PARAM_START == LOG_GROUP | LOG_START
_GROUP_STOP = 0x80


@dataclass(frozen=True)
class TocEntry:
    """One variable: its group, name and the firmware's type byte (type and flag bits)."""

    group: str
    name: str
    type_byte: int

    def __post_init__(self) -> None:
        # CMD_GET_ITEM_V2's reply is 4 + len(group) + len(name) + 2 bytes and must fit one packet
        if len(self.group) + len(self.name) + 2 > 26:
            raise ValueError(f"TOC name {self.group}.{self.name} too long for one CRTP packet")

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"


class Toc:
    """An ordered TOC: id -> entry, name -> id, CRC, and the two v2 TOC replies."""

    def __init__(self, entries: list[TocEntry], wire_mask: int = 0xFF) -> None:
        self.entries = list(entries)
        self.wire_mask = wire_mask  # log.c sends type & LOG_TYPE_MASK, param_logic.c the whole byte
        self.ids = {e.full_name: i for i, e in enumerate(self.entries)}
        if len(self.ids) != len(self.entries):
            raise ValueError("duplicate TOC names")
        self.crc = self._crc()
        self.items_served = 0  # CMD_GET_ITEM_V2 answers: a client with a cached TOC asks none

    def _records(self):
        group = None
        for e in self.entries:
            if e.group != group:
                if group is not None:
                    yield _GROUP_STOP, f"stop_{group}"
                group = e.group
                yield _GROUP_START, group
            yield e.type_byte, e.name
        if group is not None:
            yield _GROUP_STOP, f"stop_{group}"

    def _crc(self) -> int:
        crc = 0
        for type_byte, name in self._records():
            crc = zlib.crc32(struct.pack("<IB", crc, type_byte) + name.encode("ascii"))
        return crc

    def info_v2(self, extra: bytes = b"") -> bytes:
        """Return the CMD_GET_INFO_V2 reply payload: count (u16), CRC (u32), then ``extra`` (log: max blocks, ops)."""
        return struct.pack("<BHI", CMD_GET_INFO_V2, len(self.entries), self.crc) + extra

    def item_v2(self, ident: int) -> bytes:
        """Return the CMD_GET_ITEM_V2 reply payload for variable ``ident`` (just the command byte if out of range)."""
        if not 0 <= ident < len(self.entries):
            return bytes((CMD_GET_ITEM_V2,))
        e = self.entries[ident]
        return (struct.pack("<BHB", CMD_GET_ITEM_V2, ident, e.type_byte & self.wire_mask)
                + e.group.encode("ascii") + b"\0" + e.name.encode("ascii") + b"\0")

    def answer(self, data: bytes, extra: bytes = b"") -> bytes | None:
        """Return the reply to a TOC-channel request ``data``, or None for an unknown command (no answer)."""
        if not data:
            return None
        if data[0] == CMD_GET_INFO_V2:
            return self.info_v2(extra)
        if data[0] == CMD_GET_ITEM_V2 and len(data) >= 3:
            self.items_served += 1
            return self.item_v2(struct.unpack_from("<H", data, 1)[0])
        return None
