"""The parameter service, port 2 (crazyflie-firmware src/modules/src/param_logic.c, param.h).

Channels: 0 TOC (v2), 1 read, 2 write, 3 misc. Read reply: id (u16), status (0, or ENOENT), value.
Write reply: the request echoed (id, value as now stored); a write to a read-only variable gets no
answer, to an unknown id id + PARAM_NOT_FOUND. Misc: set-by-name (0) answers group, name, error;
extended type (2, v1: id, type) and v2 (7) answer id, status 0, extended type (1 = persistent); a changed value the
vehicle itself made (a controller switch refused, say) is pushed as MISC_VALUE_UPDATED (1).
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from firmware_model.crtp.packet import PORT_PARAM, Packet
from firmware_model.crtp.toc import Toc, TocEntry

READ_CH, WRITE_CH, MISC_CH = 1, 2, 3
MISC_SETBYNAME, MISC_VALUE_UPDATED, MISC_GET_EXTENDED_TYPE, MISC_GET_EXTENDED_TYPE_V2 = 0, 1, 2, 7
PARAM_NOT_FOUND = 2

# param.h type bytes and flags
UINT8, UINT16, UINT32, INT8, INT16, INT32, FLOAT = 0x08, 0x09, 0x0A, 0x00, 0x01, 0x02, 0x06
EXTENDED, CORE, RONLY = 0x10, 0x20, 0x40
_FORMATS = {UINT8: "<B", UINT16: "<H", UINT32: "<I", INT8: "<b", INT16: "<h", INT32: "<i", FLOAT: "<f"}
_RANGES = {UINT8: (0, 255), UINT16: (0, 65535), UINT32: (0, 2**32 - 1), INT8: (-128, 127),
           INT16: (-32768, 32767), INT32: (-2**31, 2**31 - 1)}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter as the firmware declares it, bound to the model."""

    group: str
    name: str
    ctype: int  # UINT8 ... FLOAT
    get: Callable[[], float]
    set: Callable[[float], None] | None  # None: read-only (PARAM_RONLY)
    core: bool = False  # PARAM_CORE
    persistent: bool = False  # PARAM_PERSISTENT: the TOC carries PARAM_EXTENDED, extended type 1

    @property
    def type_byte(self) -> int:
        return (self.ctype | (CORE if self.core else 0) | (RONLY if self.set is None else 0)
                | (EXTENDED if self.persistent else 0))


class ParamService:
    """Answers port-2 packets from a list of ParamSpec."""

    def __init__(self, specs: list[ParamSpec]) -> None:
        self.specs = specs
        self.toc = Toc([TocEntry(s.group, s.name, s.type_byte) for s in specs])
        self.writes = 0  # accepted writes (for the session summary)

    def value_bytes(self, ident: int) -> bytes:
        """Return variable ``ident``'s current value packed as its firmware type."""
        s = self.specs[ident]
        v = s.get()
        if s.ctype != FLOAT:
            lo, hi = _RANGES[s.ctype]
            v = min(hi, max(lo, int(round(v))))
        return struct.pack(_FORMATS[s.ctype], v)

    def _store(self, ident: int, raw: bytes) -> None:
        s = self.specs[ident]
        fmt = _FORMATS[s.ctype]
        if len(raw) < struct.calcsize(fmt):
            return
        v = struct.unpack_from(fmt, raw)[0]
        if s.ctype == FLOAT and not math.isfinite(v):
            return  # the firmware would store it; the model's kernels must never see a NaN gain
        s.set(float(v))  # type: ignore[misc]
        self.writes += 1

    def handle(self, pk: Packet) -> list[Packet]:
        """Return the replies to one port-2 packet."""
        d = pk.data
        if pk.channel == 0:
            reply = self.toc.answer(d)
            return [] if reply is None else [Packet(PORT_PARAM, 0, reply)]
        if len(d) < 2 and pk.channel in (READ_CH, WRITE_CH):
            return []
        if pk.channel == READ_CH:
            ident = struct.unpack_from("<H", d)[0]
            if ident >= len(self.specs):
                return [Packet(PORT_PARAM, READ_CH, d[:2] + bytes((errno.ENOENT,)))]
            return [Packet(PORT_PARAM, READ_CH, d[:2] + b"\0" + self.value_bytes(ident))]
        if pk.channel == WRITE_CH:
            ident = struct.unpack_from("<H", d)[0]
            if ident >= len(self.specs):
                return [Packet(PORT_PARAM, WRITE_CH, d[:2] + bytes((PARAM_NOT_FOUND,)))]
            if self.specs[ident].set is None:
                return []
            self._store(ident, d[2:])
            return [Packet(PORT_PARAM, WRITE_CH, d[:2] + self.value_bytes(ident))]
        if pk.channel == MISC_CH and d:
            return self._misc(d)
        return []

    def _misc(self, d: bytes) -> list[Packet]:
        if d[0] == MISC_GET_EXTENDED_TYPE and len(d) >= 3:  # deprecated v1: [cmd, id, extended type] or PARAM_NOT_FOUND
            ident = struct.unpack_from("<H", d, 1)[0]
            ok = ident < len(self.specs) and self.specs[ident].persistent
            return [Packet(PORT_PARAM, MISC_CH, d[:3] + bytes((1 if ok else PARAM_NOT_FOUND,)))]
        if d[0] == MISC_GET_EXTENDED_TYPE_V2 and len(d) >= 3:
            ident = struct.unpack_from("<H", d, 1)[0]
            if ident >= len(self.specs) or not self.specs[ident].persistent:
                return [Packet(PORT_PARAM, MISC_CH, d[:3] + bytes((errno.ENOENT,)))]
            return [Packet(PORT_PARAM, MISC_CH, d[:3] + b"\0\x01")]
        if d[0] == MISC_SETBYNAME:
            parts = d[1:].split(b"\0", 2)
            if len(parts) < 3 or not parts[2]:
                return []
            group, name, rest = parts[0].decode("ascii", "replace"), parts[1].decode("ascii", "replace"), parts[2]
            ident = self.toc.ids.get(f"{group}.{name}")
            err = 0
            if ident is None:
                err = errno.ENOENT
            elif rest[0] != self.specs[ident].ctype:
                err = errno.EINVAL
            elif self.specs[ident].set is None:
                err = errno.EACCES
            else:
                self._store(ident, rest[1:])
            head = d[:1] + parts[0] + b"\0" + parts[1] + b"\0"
            return [Packet(PORT_PARAM, MISC_CH, head + bytes((err,)))]
        return []

    def updated(self, full_name: str) -> Packet:
        """Return the MISC_VALUE_UPDATED packet announcing ``full_name``'s current value."""
        ident = self.toc.ids[full_name]
        return Packet(PORT_PARAM, MISC_CH, struct.pack("<BH", MISC_VALUE_UPDATED, ident) + self.value_bytes(ident))
