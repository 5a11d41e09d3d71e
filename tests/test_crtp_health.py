"""health.c's propeller and battery tests and the IMU mounting parameters, on the in-process emulated vehicle."""

from __future__ import annotations

import struct

import pytest

from firmware_model.crtp.health import BAT_TEST_S, FINISHED_BIT, HealthTest, specific_force
from firmware_model.crtp.packet import PORT_PARAM, Packet
from firmware_model.crtp.vehicle import TICK_S, CrtpVehicle

pytestmark = pytest.mark.unit

LEVEL = (1.0, 0.0, 0.0, 0.0)


def _run(h: HealthTest, seconds: float, vbat: float = 4.2, acc=(0.0, 0.0, 1.0)) -> list[str]:
    out, t = [], 0.0
    while h.running and t < seconds:
        t += TICK_S
        out += h.step(t, acc, vbat)
    return out


def test_a_threshold_fails_every_motor_of_a_frame_that_does_not_shake():
    h = HealthTest(threshold=1.0, start_prop=1)  # the firmware judges X+Y variance between 0.01 and the threshold
    assert h.poll(0.0, flying=False, vbat=4.2)[0].startswith("HEALTH: emulator: no vibration model")
    assert h.poll(0.0, flying=False, vbat=4.2) == []  # startPropTest was cleared when the test began
    lines = _run(h, 5.0)
    assert [ln for ln in lines if "[FAIL]" in ln] == [
        f"HEALTH: Propeller test on M{m} [FAIL]. low: 0.01, high: 1.00, measured: 0.00" for m in range(1, 5)]
    assert h.motor_pass == 1 << FINISHED_BIT and h.test_count == 1 and not h.running


def test_a_motor_whose_frame_shakes_passes_on_the_firmware_scale():
    h = HealthTest(threshold=10.0, start_prop=1)
    h.poll(0.0, flying=False, vbat=4.2)
    t, k = 0.0, 0
    while h.running:
        t += TICK_S
        k += 1
        h.step(t, (0.1 * (-1) ** k, 0.0, 1.0), 4.2)  # +-0.1 g: variance 0.01 per sample, x 100 samples = 1.0
    assert h.var_x[0] == pytest.approx(1.0, rel=0.01)  # health.c's sum of squares over its 100 samples
    assert h.motor_pass == 0x8F


def test_the_battery_test_fails_a_sag_beyond_0_7_volt():
    h = HealthTest(start_bat=1)
    h.poll(0.0, flying=False, vbat=4.0)
    lines = h.step(TICK_S, (0.0, 0.0, 1.0), 3.2) + h.step(BAT_TEST_S + TICK_S, (0.0, 0.0, 1.0), 3.9)
    assert lines == ["HEALTH: Battery sag during load test (0.80 > 0.70) [FAILED]."]
    assert (h.battery_pass, h.battery_sag) == (0, pytest.approx(0.8))


def test_the_accelerometer_reads_one_g_at_rest_and_nothing_in_free_fall():
    assert specific_force((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), LEVEL, 0.005, 9.81) == pytest.approx((0.0, 0.0, 1.0))
    fall = specific_force((0.0, 0.0, 0.0), (0.0, 0.0, -9.81 * 0.005), LEVEL, 0.005, 9.81)
    assert fall == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_an_imu_mounting_angle_is_refused_and_the_write_echoes_zero():
    v = CrtpVehicle()
    ident = v.params.toc.ids["imu_sensors.imuTheta"]
    reply = v.handle(Packet(PORT_PARAM, 2, struct.pack("<Hf", ident, 12.5)))
    assert struct.unpack_from("<f", reply[0].data, 2)[0] == 0.0  # the value as now stored
    assert v.console == ["IMU: emulator: imuTheta 12.5 deg is not modelled, the IMU stays aligned with the body (0)\n"]
