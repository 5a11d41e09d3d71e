"""The log service, port 5 (crazyflie-firmware src/modules/src/log.c, log.h).

Channels: 0 TOC (v2; the info reply adds LOG_MAX_BLOCKS 16 and LOG_MAX_OPS 128), 1 control, 2 data.
Control commands and the firmware's answers [cmd, block id, errno]: delete 2, start 3 (period byte x
10 ms), stop 4, reset 5, create v2 6, append v2 7, start v2 8 (period u16 ms). A block holds at most
26 bytes of values (4 of the 30 go to id + 24-bit ms timestamp); 16 blocks, 128 variables in all.
Period 0 runs a block once. Each value is sent as the type the client asked for (the firmware
converts). Without a packet from the client for RADIO_ACTIVITY_TIMEOUT_MS (1000 ms, Kconfig) the
link is down and, as the firmware's logRunBlock does, logging resets (all blocks deleted).
"""

from __future__ import annotations

import errno
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from firmware_model.crtp.packet import PORT_LOG, Packet
from firmware_model.crtp.toc import Toc, TocEntry

CONTROL_CH, DATA_CH = 1, 2
DELETE, START, STOP, RESET, CREATE_V2, APPEND_V2, START_V2 = 2, 3, 4, 5, 6, 7, 8
MAX_BLOCKS, MAX_OPS, MAX_LEN = 16, 128, 26
LINK_TIMEOUT_S = 1.0  # RADIO_ACTIVITY_TIMEOUT_MS

# log.h types
UINT8, UINT16, UINT32, INT8, INT16, INT32, FLOAT, FP16 = range(1, 9)
CORE = 0x20
_FORMATS = {UINT8: "<B", UINT16: "<H", UINT32: "<I", INT8: "<b", INT16: "<h", INT32: "<i", FLOAT: "<f", FP16: "<e"}
_RANGES = {UINT8: (0, 255), UINT16: (0, 65535), UINT32: (0, 2**32 - 1), INT8: (-128, 127),
           INT16: (-32768, 32767), INT32: (-2**31, 2**31 - 1)}


@dataclass(frozen=True)
class LogVar:
    """One loggable variable as the firmware declares it, bound to the model."""

    group: str
    name: str
    ctype: int  # UINT8 ... FLOAT
    get: Callable[[], float]
    core: bool = False  # LOG_ADD_CORE


def _pack(value: float, ctype: int) -> bytes:
    if ctype in (FLOAT, FP16):
        v = float(value)
        if ctype == FP16 and math.isfinite(v):
            v = max(-65504.0, min(65504.0, v))
        return struct.pack(_FORMATS[ctype], v)
    lo, hi = _RANGES[ctype]
    v = int(value) if math.isfinite(value) else 0  # the firmware's C conversion truncates
    return struct.pack(_FORMATS[ctype], min(hi, max(lo, v)))


@dataclass
class _Block:
    ops: list[tuple[int, int]] = field(default_factory=list)  # (variable id, type sent)
    period_s: float = 0.0
    next_t: float | None = None  # None: stopped

    @property
    def length(self) -> int:
        return sum(struct.calcsize(_FORMATS[t]) for _, t in self.ops)


class LogService:
    """Answers port-5 packets and emits the due log-data packets at ``tick``."""

    def __init__(self, variables: list[LogVar]) -> None:
        self.vars = variables
        self.toc = Toc([TocEntry(v.group, v.name, v.ctype | (CORE if v.core else 0)) for v in variables],
                       wire_mask=0x0F)
        self.blocks: dict[int, _Block] = {}
        self.sent = 0  # log-data packets sent

    def _ops_used(self) -> int:
        return sum(len(b.ops) for b in self.blocks.values())

    def _append(self, bid: int, settings: bytes) -> int:
        block = self.blocks.get(bid)
        if block is None:
            return errno.ENOENT
        for i in range(0, len(settings) - 2, 3):
            fetch, ident = settings[i], struct.unpack_from("<H", settings, i + 1)[0]
            ctype = fetch & 0x0F
            if ctype not in _FORMATS:
                return errno.EINVAL
            if block.length + struct.calcsize(_FORMATS[ctype]) > MAX_LEN:
                return errno.E2BIG
            if self._ops_used() >= MAX_OPS:
                return errno.ENOMEM
            if ident >= len(self.vars):  # 0xFFFF (a raw memory address) included: the model has no memory map
                return errno.ENOENT
            block.ops.append((ident, ctype))
        return 0

    def _start(self, bid: int, period_s: float, t: float) -> int:
        block = self.blocks.get(bid)
        if block is None:
            return errno.ENOENT
        block.period_s = period_s
        block.next_t = t if period_s <= 0.0 else t + period_s  # a timer fires after one period; 0 = once, now
        return 0

    def _control(self, d: bytes, t: float) -> int:
        cmd, bid = d[0], d[1] if len(d) > 1 else 0
        if cmd == CREATE_V2:
            if bid in self.blocks:
                return errno.EEXIST
            if len(self.blocks) >= MAX_BLOCKS:
                return errno.ENOMEM
            self.blocks[bid] = _Block()
            return self._append(bid, d[2:])
        if cmd == APPEND_V2:
            return self._append(bid, d[2:])
        if cmd == DELETE:
            return 0 if self.blocks.pop(bid, None) is not None else errno.ENOENT
        if cmd == START and len(d) >= 3:
            return self._start(bid, d[2] * 0.010, t)
        if cmd == START_V2 and len(d) >= 4:
            return self._start(bid, struct.unpack_from("<H", d, 2)[0] / 1000.0, t)
        if cmd == STOP:
            if bid not in self.blocks:
                return errno.ENOENT
            self.blocks[bid].next_t = None
            return 0
        if cmd == RESET:
            self.blocks.clear()
            return 0
        return errno.ENOEXEC

    def handle(self, pk: Packet, t: float) -> list[Packet]:
        """Return the replies to one port-5 packet received at vehicle time ``t`` (s)."""
        if pk.channel == 0:
            reply = self.toc.answer(pk.data, bytes((MAX_BLOCKS, MAX_OPS)))
            return [] if reply is None else [Packet(PORT_LOG, 0, reply)]
        if pk.channel == CONTROL_CH and pk.data:
            ret = self._control(pk.data, t)
            bid = pk.data[1] if len(pk.data) > 1 else 0
            return [Packet(PORT_LOG, CONTROL_CH, bytes((pk.data[0], bid, ret)))]
        return []

    def tick(self, t: float, link_up: bool) -> list[Packet]:
        """Return the log-data packets due at vehicle time ``t``; reset everything when the link is down."""
        if not self.blocks:
            return []
        if not link_up:
            self.blocks.clear()
            return []
        out = []
        stamp = struct.pack("<I", int(t * 1000.0) & 0xFFFFFF)[:3]
        for bid, block in self.blocks.items():
            if block.next_t is None or t + 1e-9 < block.next_t:
                continue
            data = bytes((bid,)) + stamp + b"".join(_pack(self.vars[i].get(), ct) for i, ct in block.ops)
            out.append(Packet(PORT_LOG, DATA_CH, data))
            if block.period_s <= 0.0:
                block.next_t = None
            else:
                block.next_t += block.period_s
                if block.next_t < t:  # fell behind (a stalled loop): skip, as a timer does, never burst
                    block.next_t = t + block.period_s
        self.sent += len(out)
        return out
