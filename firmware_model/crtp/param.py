"""The parameter service, port 2 (crazyflie-firmware src/modules/src/param_logic.c, param_task.c, param.h).

Channels: 0 TOC (v2; the v1 commands get the firmware's "not supported" answers: info with count 0, an
empty item), 1 read, 2 write, 3 misc. Read reply: id (u16), status (0, or ENOENT), value. Write reply:
the request echoed (id, value as now stored); a write to a read-only variable gets no answer, to an
unknown id id + ENOENT. Misc commands, each answered [cmd, id (u16), ...] as the firmware does:
set-by-name (0) answers group, name, error; extended type v1 (2: the type, or ENOENT) and v2 (7: 0, the
type; or ENOENT) for the variables the TOC marks PARAM_EXTENDED (extended type 1 = persistent);
persistent store (3: 0, or ENOENT for an unknown id), get state (4: 1 stored / 0 not stored, the default
value, the stored value if stored; or ENOENT), clear (5: 0, or ENOENT when nothing is stored); default
value v1 (6: the value) and v2 (8: 0, the value), ENOENT for an unknown id or a read-only variable (the
firmware has no default for those). Like the firmware, store/get-state/clear take any existing id (cflib
asks only for the persistent ones). The default value is the variable's value when the vehicle started.
The emulator has no EEPROM: stored values live in this process's memory, are reported by get-state and
cleared by clear, and are never applied (the firmware applies them at boot; the emulator does not
reboot, and a new emulator process starts with nothing stored). An unknown misc command gets no
answer, as from the firmware. A changed value the vehicle itself made (a controller switch refused,
say) is pushed as MISC_VALUE_UPDATED (1).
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
MISC_PERSISTENT_STORE, MISC_PERSISTENT_GET_STATE, MISC_PERSISTENT_CLEAR = 3, 4, 5
MISC_GET_DEFAULT_VALUE, MISC_GET_DEFAULT_VALUE_V2 = 6, 8
PARAM_NOT_FOUND = errno.ENOENT  # what param_logic.c answers for an unknown id
EXTENDED_PERSISTENT = 1  # PARAM_PERSISTENT >> 8, the extended type byte
PERSISTENT_NOT_STORED, PERSISTENT_STORED = 0, 1
TOC_CMD_GET_ITEM_V1, TOC_CMD_GET_INFO_V1 = 0, 1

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
        self.defaults = [self.value_bytes(i) for i in range(len(specs))]  # the values at start-up
        self.stored: dict[int, bytes] = {}  # the emulated EEPROM (in memory): id -> value as stored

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
            if d and d[0] == TOC_CMD_GET_INFO_V1:  # "Param API V1 not supported anymore": count 0
                return [Packet(PORT_PARAM, 0, bytes((TOC_CMD_GET_INFO_V1, 0, 0, 0)))]
            if d and d[0] == TOC_CMD_GET_ITEM_V1:
                return [Packet(PORT_PARAM, 0, bytes((TOC_CMD_GET_ITEM_V1,)))]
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
            if d[0] == MISC_SETBYNAME:
                return self._set_by_name(d)
            if len(d) >= 3 and d[0] in _BY_ID:
                ident = struct.unpack_from("<H", d, 1)[0]
                tail = _BY_ID[d[0]](self, ident) if ident < len(self.specs) else bytes((errno.ENOENT,))
                return [Packet(PORT_PARAM, MISC_CH, d[:3] + tail)]
        return []

    def _extended_v1(self, ident: int) -> bytes:
        return bytes((EXTENDED_PERSISTENT if self.specs[ident].persistent else errno.ENOENT,))

    def _extended_v2(self, ident: int) -> bytes:
        return b"\0" + bytes((EXTENDED_PERSISTENT,)) if self.specs[ident].persistent else bytes((errno.ENOENT,))

    def _persistent_store(self, ident: int) -> bytes:
        self.stored[ident] = self.value_bytes(ident)
        return b"\0"

    def _persistent_get_state(self, ident: int) -> bytes:
        raw = self.stored.get(ident)
        if raw is None:
            return bytes((PERSISTENT_NOT_STORED,)) + self.defaults[ident]
        return bytes((PERSISTENT_STORED,)) + self.defaults[ident] + raw

    def _persistent_clear(self, ident: int) -> bytes:
        return b"\0" if self.stored.pop(ident, None) is not None else bytes((errno.ENOENT,))  # kveDelete: no key

    def _default_v1(self, ident: int) -> bytes:
        return bytes((errno.ENOENT,)) if self.specs[ident].set is None else self.defaults[ident]

    def _default_v2(self, ident: int) -> bytes:
        return bytes((errno.ENOENT,)) if self.specs[ident].set is None else b"\0" + self.defaults[ident]

    def _set_by_name(self, d: bytes) -> list[Packet]:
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

    def updated(self, full_name: str) -> Packet:
        """Return the MISC_VALUE_UPDATED packet announcing ``full_name``'s current value."""
        ident = self.toc.ids[full_name]
        return Packet(PORT_PARAM, MISC_CH, struct.pack("<BH", MISC_VALUE_UPDATED, ident) + self.value_bytes(ident))


# misc commands addressed by variable id (cmd, id u16): the answer after [cmd, id], for an existing id
_BY_ID: dict[int, Callable[[ParamService, int], bytes]] = {
    MISC_GET_EXTENDED_TYPE: ParamService._extended_v1,
    MISC_GET_EXTENDED_TYPE_V2: ParamService._extended_v2,
    MISC_PERSISTENT_STORE: ParamService._persistent_store,
    MISC_PERSISTENT_GET_STATE: ParamService._persistent_get_state,
    MISC_PERSISTENT_CLEAR: ParamService._persistent_clear,
    MISC_GET_DEFAULT_VALUE: ParamService._default_v1,
    MISC_GET_DEFAULT_VALUE_V2: ParamService._default_v2,
}
