"""The trajectory memory (port 4) and the planner's Poly4D trajectories (port 8), packet by packet.

The pieces here are our own polynomials; what they must do is the firmware's: pptraj.c piecewise_eval
(stretched by the timescale, held at rest after the end), plan_start_trajectory's relative shift and
turn, piecewise_eval_reversed, and crtp_mem.c's answers.
"""

from __future__ import annotations

import errno
import math
import struct

import numpy as np
import pytest

from firmware_model.crtp.high_level import (
    DEFINE_TRAJECTORY,
    IDLE,
    START_TRAJECTORY_2,
    Goal,
    HighLevelCommander,
)
from firmware_model.crtp.memory import MEM_TYPE_TRAJ, MemoryService
from firmware_model.crtp.packet import PORT_MEM, PORT_SETPOINT_HL, Packet

pytestmark = pytest.mark.unit

HOVER = Goal((0.5, -0.2, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
# piece 1 (2 s): x = 0.1 t^2, y = 0.05 t, z = 0, yaw = 0.2 t; piece 2 (1 s): x = 0.4 + 0.4 t, y = 0.1, yaw 0.4
PIECES = [
    (2.0, [0, 0, 0.1, 0, 0, 0, 0, 0], [0, 0.05, 0, 0, 0, 0, 0, 0], [0] * 8, [0, 0.2, 0, 0, 0, 0, 0, 0]),
    (1.0, [0.4, 0.4, 0, 0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0, 0, 0], [0] * 8, [0.4, 0, 0, 0, 0, 0, 0, 0]),
]


def _pack(pieces) -> bytes:
    return b"".join(struct.pack("<33f", *x, *y, *z, *yaw, d) for d, x, y, z, yaw in pieces)


def _upload(hl: HighLevelCommander, mem: MemoryService, data: bytes, offset: int = 0) -> None:
    for i in range(0, len(data), 24):
        (reply,) = mem.handle(Packet(PORT_MEM, 2, struct.pack("<BI", 0, offset + i) + data[i:i + 24]))
        assert reply.data[5] == 0


def _cmd(hl: HighLevelCommander, t: float, data: bytes, cur: Goal = HOVER) -> int:
    (reply,) = hl.handle(Packet(PORT_SETPOINT_HL, 0, data), t, cur)
    return reply.data[3]


def _start(hl, t, ident=1, relative=False, rel_yaw=False, rev=False, timescale=1.0, cur=HOVER) -> int:
    return _cmd(hl, t, struct.pack("<BBBBBBf", START_TRAJECTORY_2, 0, relative, rel_yaw, rev, ident, timescale), cur)


def _ready(offset: int = 0) -> tuple[HighLevelCommander, MemoryService]:
    hl = HighLevelCommander()
    mem = MemoryService([(MEM_TYPE_TRAJ, hl.memory)])
    _upload(hl, mem, _pack(PIECES), offset)
    assert _cmd(hl, 0.0, struct.pack("<BBBBIB", DEFINE_TRAJECTORY, 1, 1, 0, offset, len(PIECES))) == 0
    return hl, mem


def test_memory_service_answers_as_crtp_mem():
    hl = HighLevelCommander()
    mem = MemoryService([(MEM_TYPE_TRAJ, hl.memory)])
    assert mem.handle(Packet(PORT_MEM, 0, bytes((1,))))[0].data == bytes((1, 1))
    info = mem.handle(Packet(PORT_MEM, 0, bytes((2, 0))))[0].data
    assert info[:3] == bytes((2, 0, 0x12)) and struct.unpack_from("<I", info, 3)[0] == 4096 and len(info) == 15
    assert mem.handle(Packet(PORT_MEM, 0, bytes((2, 1)))) == []  # no memory 1
    mem.handle(Packet(PORT_MEM, 2, struct.pack("<BI", 0, 100) + b"abc"))
    assert mem.handle(Packet(PORT_MEM, 1, struct.pack("<BIB", 0, 99, 5)))[0].data[5:] == b"\0\0abc\0"
    for ch, body in ((1, struct.pack("<BIB", 0, 4094, 3)), (2, struct.pack("<BI", 0, 4095) + b"ab"),
                     (1, struct.pack("<BIB", 3, 0, 1))):
        assert mem.handle(Packet(PORT_MEM, ch, body))[0].data[5] == errno.EIO


def test_trajectory_flies_its_pieces_then_holds_the_end_at_rest():
    hl, _ = _ready(offset=264)  # anywhere in the memory
    assert _start(hl, 10.0) == 0
    for tau, x, y, yaw in ((0.5, 0.025, 0.025, 0.1), (2.0, 0.4, 0.1, 0.4), (2.5, 0.6, 0.1, 0.4)):
        g = hl.goal(10.0 + tau)
        assert g.pos[:2] == pytest.approx((x, y)) and g.yaw == pytest.approx(yaw) and not hl.finished
    g = hl.goal(10.5)
    assert g.vel[:2] == pytest.approx((0.1, 0.05)) and g.acc[0] == pytest.approx(0.2)
    g = hl.goal(20.0)
    assert g.pos[0] == pytest.approx(0.8) and g.vel == (0.0, 0.0, 0.0) and hl.finished and hl.state != IDLE


def test_timescale_stretches_time():
    hl, _ = _ready()
    _start(hl, 0.0, timescale=2.0)
    g = hl.goal(1.0)  # half way through the first piece, at half the speed
    assert g.pos[0] == pytest.approx(0.025) and g.vel[0] == pytest.approx(0.05)


def test_relative_shifts_to_the_planner_and_relative_yaw_turns_about_z():
    hl, _ = _ready()
    _start(hl, 0.0, relative=True)
    assert hl.goal(0.0).pos == pytest.approx(HOVER.pos)
    assert hl.goal(3.0).pos == pytest.approx((0.5 + 0.8, -0.2 + 0.1, 1.0))
    hl, _ = _ready()
    turned = Goal(HOVER.pos, HOVER.vel, HOVER.acc, math.pi / 2)
    _start(hl, 0.0, relative=True, rel_yaw=True, cur=turned)
    g = hl.goal(3.0)  # the path's +x is the vehicle's heading, +y world
    assert g.pos == pytest.approx((0.5 - 0.1, -0.2 + 0.8, 1.0), abs=1e-6) and g.yaw == pytest.approx(0.4 + math.pi / 2)


def test_reversed_flies_the_pieces_backwards():
    hl, _ = _ready()
    _start(hl, 0.0, rev=True)
    assert hl.goal(0.0).pos[0] == pytest.approx(0.8) and hl.goal(0.0).vel[0] == pytest.approx(-0.4)
    assert hl.goal(1.0).pos[0] == pytest.approx(0.4)
    assert hl.goal(3.0).pos[:2] == pytest.approx((0.0, 0.0)) and not hl.finished
    assert hl.goal(4.0).vel == (0.0, 0.0, 0.0) and hl.finished


def test_refusals_where_the_firmware_would_fly_garbage():
    hl, mem = _ready()
    assert _start(hl, 0.0, ident=7) == 0 and hl.state == IDLE  # never defined: 0, nothing flown (as the firmware)
    assert _start(hl, 0.0, timescale=0.0) == errno.EINVAL
    assert _cmd(hl, 0.0, struct.pack("<BBBBIB", DEFINE_TRAJECTORY, 2, 1, 0, 4000, 2)) == 0
    assert _start(hl, 0.0, ident=2) == errno.EINVAL  # pieces beyond the 4096 bytes
    _upload(hl, mem, struct.pack("<f", float("nan")), offset=4)
    assert _start(hl, 0.0) == errno.EINVAL and hl.state == IDLE
    assert _cmd(hl, 0.0, struct.pack("<BBBBIB", DEFINE_TRAJECTORY, 3, 1, 1, 0, 1)) == 0  # compressed
    assert _start(hl, 0.0, ident=3) == errno.ENOEXEC
    assert _cmd(hl, 0.0, struct.pack("<BBBBIB", DEFINE_TRAJECTORY, 31, 1, 0, 0, 1)) == errno.ENOEXEC
    hl.blocked = True
    assert _start(hl, 0.0) == errno.EBUSY


def test_pieces_are_read_as_float32_like_the_firmware():
    hl, _ = _ready()
    _start(hl, 0.0)
    assert hl.trajectory is not None
    coef = hl.trajectory.pieces[0][1][0]
    assert coef[2] == np.float32(0.1)  # the uploaded float, not 0.1
