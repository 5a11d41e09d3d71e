"""The goTo on the MAVLink wire (docs/CONTRACT.md, Command path): how the host encodes it, and that a vehicle
without a high-level commander (the PX4-like emulator) ignores it with a warning instead of flying it."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4.core import CoreConfig, VehicleCore  # noqa: E402
from firmware_model.px4.handlers import MessageHandler  # noqa: E402
from firmware_model.wire.mavlink import TYPEMASK_GOTO, TYPEMASK_GOTO_POSITION, TYPEMASK_POSITION  # noqa: E402
from hil.vehicle.client import setpoint_message  # noqa: E402

pytestmark = pytest.mark.unit

M = mavlink2


class _Out:
    """A MAVLink encoder writing into a byte buffer, decoded back on demand."""

    def __init__(self, sysid: int, compid: int = 1) -> None:
        self.buf = bytearray()
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=compid)

    def write(self, data: bytes) -> None:
        self.buf.extend(data)

    def messages(self) -> list:
        out = M.MAVLink(None).parse_buffer(bytes(self.buf)) or []
        self.buf.clear()
        return out


class _Links:
    def __init__(self, sysid: int) -> None:
        self.links = [_Out(sysid)]
        self.schedules: list = []


def _sent(goto_s: float | None):
    host = _Out(255, 190)
    host.mav.send(setpoint_message(host.mav, 1, (0.1, 0.2, 0.9), None, None, 0.0, 1234, goto_s))
    (msg,) = host.messages()
    return msg


def test_a_goto_is_a_position_setpoint_with_bit_12_and_its_duration_in_yaw_rate():
    msg = _sent(2 / 30)
    assert msg.type_mask == TYPEMASK_GOTO_POSITION == TYPEMASK_POSITION | TYPEMASK_GOTO == 6648
    assert msg.yaw_rate == pytest.approx(2 / 30)
    assert (msg.x, msg.y, msg.z) == pytest.approx((0.2, 0.1, -0.9))  # NED, as every setpoint
    plain = _sent(None)
    assert plain.type_mask == TYPEMASK_POSITION and plain.yaw_rate == 0.0


def test_a_vehicle_without_a_high_level_commander_ignores_a_goto_and_says_so():
    core = VehicleCore(CoreConfig())
    links = _Links(core.sysid)
    handler = MessageHandler(core, links)
    handler.handle(links.links[0], _sent(1 / 30))
    texts = [m.text for m in links.links[0].messages() if m.get_type() == "STATUSTEXT"]
    assert "Offboard: goTo needs a Crazyflie, ignored" in texts, texts
    assert core.commander.setpoint_t is None  # nothing entered the offboard stream: OFFBOARD stays refused
