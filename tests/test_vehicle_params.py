"""Parameters with PX4's metadata (issue 14): type, min, max; refused writes answered with the value in force.

Before: PARAM_SET of the wrong type was accepted (PX4 refuses it) and controller gains had no
bounds at all (one write dropped a hovering vehicle to the floor).
"""

from __future__ import annotations

import math
import os
import struct
import time

import pytest

os.environ["MAVLINK20"] = "1"
from emulate_harness import connect, start_emulator  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from firmware_model.crazyflie.controllers import CONTROLLERS  # noqa: E402
from firmware_model.crazyflie.simulator import Simulator  # noqa: E402
from firmware_model.px4.params import (  # noqa: E402
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    Param,
    ParamTable,
    gain_range,
)

M = mavutil.mavlink


@pytest.mark.unit
def test_a_write_of_the_wrong_type_or_outside_min_max_is_refused_and_the_value_stays():
    table = ParamTable([Param("A_REAL", MAV_PARAM_TYPE_REAL32, 1.0, min=0.0, max=2.0, unit="m"),
                        Param("B_INT", MAV_PARAM_TYPE_INT32, 3.0, min=0, max=7)])
    assert table.set("A_REAL", 1.0, param_type=MAV_PARAM_TYPE_INT32) == "type INT32, must be FLOAT"
    assert table.set("B_INT", 4.0, param_type=MAV_PARAM_TYPE_REAL32) == "type FLOAT, must be INT32"
    assert table.set("A_REAL", 2.5, param_type=MAV_PARAM_TYPE_REAL32) == "must be in [0, 2] m"
    assert table.set("B_INT", 8.0) == "must be in [0, 7]"
    assert table.set("A_REAL", math.nan) == "must be finite"
    assert (table.get("A_REAL"), table.get("B_INT")) == (1.0, 3.0)
    assert table.set("A_REAL", 2.0, param_type=MAV_PARAM_TYPE_REAL32) is None and table.get("A_REAL") == 2.0


def _hovers(controller: str, name: str, value: float) -> str | None:
    """Return why the model does not hover and settle on a 10 cm step with gain ``name`` = ``value``, or None."""
    sim = Simulator(controller=controller)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.set_gain(name, value)
    for k in range(30):  # 3 s, setpoint streamed at 10 Hz
        sim.set_setpoint((0.1, 0.0, 1.1))
        sim.step(100)
        p = sim.state().pos
        if not all(math.isfinite(v) for v in p) or p[2] < 0.5:
            return f"fell to z = {p[2]:.2f} m"
        if k >= 15 and abs(p[0] - 0.1) + abs(p[2] - 1.1) > 0.3:
            return f"still {abs(p[0] - 0.1) + abs(p[2] - 1.1):.2f} m off after {0.1 * (k + 1):.1f} s"
    return None


@pytest.mark.unit
def test_every_gain_at_either_bound_still_hovers_and_settles():
    failures = []
    for cname, spec in CONTROLLERS.items():
        for gain in spec.gains:
            for value in gain_range(gain.name, gain.default):
                why = _hovers(cname, gain.name, value)
                if why:
                    failures.append(f"{cname} {gain.name} = {value:g}: {why}")
    assert failures == []


@pytest.mark.unit
def test_the_write_that_dropped_a_vehicle_is_outside_the_bounds():
    lo, hi = gain_range("CF_PID_THR_BASE", 36000.0)
    assert not lo <= 0.0 <= hi and _hovers("pid", "CF_PID_THR_BASE", 0.0) is not None  # what the bound keeps out


def _set(conn, name: str, value: float, ptype: int):
    """Write ``name``; return (the PARAM_VALUE answer, the text of a STATUSTEXT naming it or None)."""
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == M.MAV_PARAM_TYPE_INT32 else value
    conn.mav.param_set_send(conn.target_system, 1, name.encode(), wire, ptype)
    answer = text = None
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and answer is None:
        m = conn.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=0.2)
        if m is not None and m.get_type() == "STATUSTEXT" and name in m.text:
            text = m.text
        elif m is not None and m.get_type() == "PARAM_VALUE" and m.param_id == name:
            answer = m
    return answer, text


@pytest.mark.integration
def test_the_vehicle_refuses_wrong_type_and_unbounded_gains_with_value_and_statustext(instance):
    emu = start_emulator(instance, speed=4.0)
    try:
        conn = connect(emu)
        pv, text = _set(conn, "MIS_TAKEOFF_ALT", 3, M.MAV_PARAM_TYPE_INT32)  # PX4 refuses a FLOAT param written as INT32
        assert pv.param_type == M.MAV_PARAM_TYPE_REAL32 and pv.param_value == pytest.approx(1.0)
        assert text == "MIS_TAKEOFF_ALT: type INT32, must be FLOAT"
        pv, text = _set(conn, "CF_PID_THR_BASE", 0.0, M.MAV_PARAM_TYPE_REAL32)
        assert pv.param_value == pytest.approx(36000.0)
        assert text == "CF_PID_THR_BASE: must be in [28800, 45000] PWM"
        pv, text = _set(conn, "CF_PID_XY_KP", 3.0, M.MAV_PARAM_TYPE_REAL32)  # inside: taken, no complaint
        assert pv.param_value == pytest.approx(3.0) and text is None
        conn.close()
    finally:
        assert emu.stop() == 0
