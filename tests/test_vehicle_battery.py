"""The emulated PX4 vehicle's SYS_STATUS battery: the flight model's supply voltage, not a constant."""

from __future__ import annotations

import dataclasses
import os

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.crazyflie.params import crazyflie2  # noqa: E402
from firmware_model.px4 import telemetry  # noqa: E402
from firmware_model.px4.core import CoreConfig, VehicleCore  # noqa: E402

pytestmark = pytest.mark.unit


def _sys_status(core: VehicleCore):
    out = bytearray()

    class Sink:
        def write(self, buf: bytes) -> None:
            out.extend(buf)

    mav = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    telemetry.send(mav, mavlink2.MAVLINK_MSG_ID_SYS_STATUS, core.snapshot())
    return mavlink2.MAVLink(None).parse_char(bytes(out))


@pytest.mark.parametrize("volts", [3.7, 3.95])
def test_sys_status_carries_the_voltage_the_model_drives_its_motors_with(volts):
    # before: 3.90 V whatever the profile said, while the motors were driven with [vehicle] battery_voltage
    core = VehicleCore(CoreConfig(params=dataclasses.replace(crazyflie2(), battery_voltage=volts)))
    msg = _sys_status(core)
    assert msg.voltage_battery == round(volts * 1000)
    assert msg.battery_remaining == -1  # the model has no charge to estimate: MAVLink's "not estimated"
