"""NAV_TAKEOFF as PX4 reads it: a finite param7 is an AMSL altitude, NaN is MIS_TAKEOFF_ALT above home."""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink: a v1 mavutil would rebuild its codec on the first v2 frame
from emulate_harness import command, connect, start_emulator, wait_for
from pymavlink import mavutil  # noqa: E402

from firmware_model.px4.commander import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    ORIGIN_AMSL_M,
    Commander,
    Estimate,
)
from firmware_model.wire.px4 import Px4Mode

M = mavutil.mavlink
NAN = float("nan")
FLOOR_Z = 0.3  # m: the lab floor (and home) above the lab frame's z = 0, so AMSL and "above home" differ
PARAMS = {"MIS_TAKEOFF_ALT": 1.0, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "COM_DISARM_LAND": 2.0,
          "COM_DISARM_PRFLT": 10.0}


def _climb(c: Commander, z: float) -> float:
    """Follow the commander's takeoff setpoint exactly until it holds; return the height reached."""
    t = 0.0
    while c.mode is Px4Mode.TAKEOFF and t < 20.0:
        t += 0.005
        z = c.update(t, Estimate((0.0, 0.0, z), (0.0, 0.0, 0.0), 0.0, True), z <= FLOOR_Z).pos[2]
    assert c.mode is Px4Mode.HOLD
    return z


@pytest.mark.unit
@pytest.mark.parametrize("param7, reached", [
    (ORIGIN_AMSL_M + 1.2, 1.2),  # AMSL: lab z 1.2, i.e. 0.9 m above home (not 1.2 above it)
    (NAN, FLOOR_Z + 1.0),  # MIS_TAKEOFF_ALT above home
])
def test_param7_is_amsl_and_nan_is_mis_takeoff_alt_above_home(param7, reached):
    c = Commander(PARAMS.__getitem__, (0.0, 0.0, FLOOR_Z))
    assert c.home_amsl == pytest.approx(ORIGIN_AMSL_M + FLOOR_Z)
    c.update(0.0, Estimate((0.0, 0.0, FLOOR_Z), (0.0, 0.0, 0.0), 0.0, True), True)
    assert c.arm(0.0) == MAV_RESULT_ACCEPTED
    assert c.takeoff(param7) == MAV_RESULT_ACCEPTED
    assert _climb(c, FLOOR_Z) == pytest.approx(reached, abs=0.05)


@pytest.mark.unit
def test_an_amsl_altitude_at_or_below_home_is_refused():
    c = Commander(PARAMS.__getitem__, (0.0, 0.0, FLOOR_Z))
    c.update(0.0, Estimate((0.0, 0.0, FLOOR_Z), (0.0, 0.0, 0.0), 0.0, True), True)
    c.arm(0.0)
    assert c.takeoff(ORIGIN_AMSL_M + 0.35) == MAV_RESULT_DENIED  # 1 m "above home" before; 0.05 m above it now
    assert c.mode is not Px4Mode.TAKEOFF
    assert "above home" in c.messages[-1][1]


@pytest.mark.integration
def test_takeoff_to_the_amsl_altitude_home_position_reports_over_udp(tmp_path, instance):
    profile = tmp_path / "lab.toml"
    profile.write_text(f"[vehicle]\nground_z = {FLOOR_Z}\n")
    emu = start_emulator(instance, "--profile", str(profile), speed=4.0)
    conn = None
    try:
        conn = connect(emu)
        assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
        home = wait_for(conn, lambda m: True, "HOME_POSITION", 3.0)
        assert command(conn, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN) == M.MAV_RESULT_ACCEPTED
        origin = wait_for(conn, lambda m: True, "GPS_GLOBAL_ORIGIN", 3.0)
        home_amsl = home.altitude / 1000.0
        assert home_amsl == pytest.approx(origin.altitude / 1000.0 - home.z, abs=1e-3)  # consistent with the NED z
        assert home.z == pytest.approx(-FLOOR_Z, abs=1e-6)
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        target_amsl = home_amsl + 0.7
        assert command(conn, M.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, target_amsl) == M.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 15.0
        pos = None
        while time.monotonic() < deadline:
            hb = wait_for(conn, lambda m: True, "HEARTBEAT", 2.0)
            pos = wait_for(conn, lambda m: True, "LOCAL_POSITION_NED", 1.0)
            if hb is not None and hb.custom_mode == Px4Mode.HOLD.custom_mode and pos is not None and -pos.z > 0.8:
                break
        assert pos is not None
        # at the AMSL target, 0.7 m above home (lab z 1.0), not param7 above home (lab z 1.3)
        assert origin.altitude / 1000.0 - pos.z == pytest.approx(target_amsl, abs=0.08)
        assert not math.isclose(-pos.z, target_amsl + FLOOR_Z, abs_tol=0.1)
    finally:
        if conn is not None:
            conn.close()
        assert emu.stop() == 0, emu.stderr
