"""`hil gateway` in front of the CRTP emulator, seen from MAVLink: PX4 heartbeat, battery, parameters, refusals, link loss."""

from __future__ import annotations

import os
import subprocess
import time

import pytest
from crtp_support import crtp_server

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import GATEWAY_READY
from hil.fly.children import gateway_argv

pytestmark = pytest.mark.integration
os.environ.setdefault("MAVLINK20", "1")


def _statustexts(m, seconds: float) -> list[str]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        msg = m.recv_match(blocking=True, timeout=0.1)
        if msg is not None and msg.get_type() == "STATUSTEXT":
            out.append(msg.text)
    return out


def test_gateway_serves_the_crazyflie_as_a_px4_vehicle(instance, tmp_path):
    from pymavlink import mavutil

    with crtp_server(instance) as server:
        v = server.vehicle
        gw = subprocess.Popen(gateway_argv(crazyflie=ports(instance).crtp_uri, instance=instance,
                                           extra=("--cache", str(tmp_path))),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert gw.stdout.readline().startswith(GATEWAY_READY)
            m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{14540 + instance}")
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
            assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and m.target_system == 1 + instance
            st = m.recv_match(type="SYS_STATUS", blocking=True, timeout=5)
            assert st.voltage_battery == pytest.approx(v.log_state.vbat * 1000.0, abs=20)  # pm.vbat, not a constant
            m.mav.param_set_send(1 + instance, 1, b"CF_PID_XY_KP", 3.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            m.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
            time.sleep(0.3)
            assert v.gain("pid", "CF_PID_XY_KP") == pytest.approx(3.0)  # posCtlPid.xKp and .yKp on the Crazyflie
            v.supervisor.estop_requested = True  # the Crazyflie locks: it will refuse to arm
            time.sleep(0.3)
            m.mav.command_long_send(1 + instance, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            texts = _statustexts(m, 2.0)
            assert any("Crazyflie refused to arm" in t for t in texts), texts
            assert not v.sim.armed
        finally:
            gw.terminate()
            gw.wait(10)


def test_a_lost_link_is_reported_and_the_estimate_goes_invalid(instance, tmp_path):
    import threading

    from firmware_model.gateway.stack import CflibCrazyflie
    from firmware_model.gateway.vehicle import GatewayVehicle
    from firmware_model.px4.vehicle import VehicleConfig

    with crtp_server(instance):
        stack = CflibCrazyflie(f"udp://127.0.0.1:{19850 + instance}", cache_dir=str(tmp_path))
        gw = GatewayVehicle(VehicleConfig(instance=instance), stack)
        said: list[str] = []
        gw.core.commander._say = lambda severity, text: said.append(text)  # what would go out as STATUSTEXT
        stop = threading.Event()
        th = threading.Thread(target=lambda: gw.run(stop.is_set), daemon=True)
        th.start()
        time.sleep(1.0)
        assert stack.estimate_valid
    time.sleep(1.5)  # the emulator is gone
    stop.set()
    th.join(5)
    gw.close()
    stack.close()
    assert not stack.estimate_valid
    assert any("Crazyflie link lost" in t for t in said), said
