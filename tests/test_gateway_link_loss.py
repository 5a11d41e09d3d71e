"""`hil gateway` losing the MAVLink host mid-flight (issue 21): offboard loss, and the Crazyflie lands."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from emulate_harness import wait_for
from gateway_support import FALL_MPS, disarmed, gateway, take_off, touchdown_speed, until

from firmware_model.crtp.supervisor import LOCKED
from firmware_model.wire.ports import ports
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.integration

COM_OF_LOSS_T = 1.0  # s, the vehicle's default (docs/CONTRACT.md, Offboard loss)

# a MAVLink host, a pymavlink script: it streams a moving target at 50 Hz, asks for OFFBOARD, prints "offboard"
# once accepted, and streams on until it is killed
HOST = r"""
import math, sys, time
from pymavlink import mavutil
port, sysid, main_mode = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=246, source_component=191, dialect="common")
t0, asked, told = time.monotonic(), False, False
while True:
    t = time.monotonic() - t0
    m.mav.set_position_target_local_ned_send(0, sysid, 1, 1, 2552, 0.3 * math.sin(1.5 * t), 0.2 * math.sin(t),
                                             -(1.0 + 0.2 * math.sin(2.0 * t)), 0, 0, 0, 0, 0, 0, 0, 0)
    if t > 0.5 and not asked:
        m.mav.command_long_send(sysid, 1, 176, 0, 1, main_mode, 0, 0, 0, 0, 0)  # DO_SET_MODE, custom: OFFBOARD
        asked = True
    ack = m.recv_match(type="COMMAND_ACK", blocking=False)
    if ack is not None and ack.command == 176 and ack.result == 0 and not told:
        print("offboard", flush=True)
        told = True
    time.sleep(0.02)
"""


def test_a_host_lost_in_offboard_lands_the_crazyflie_after_com_of_loss_t(instance, tmp_path):
    with gateway(instance, str(tmp_path)) as (server, gw, conn):
        v = server.vehicle
        take_off(conn, v)
        host = subprocess.Popen([sys.executable, "-c", HOST, str(ports(instance).api_local), str(1 + instance),
                                 str(int(Px4Mode.OFFBOARD.value[0]))], stdout=subprocess.PIPE, text=True)
        try:
            assert host.stdout.readline() == "offboard\n"
            time.sleep(2.0)  # flying the host's moving target
        finally:
            host.send_signal(signal.SIGKILL)  # the host dies mid-flight: not a word more
            host.wait(5)
        lost = time.monotonic()
        until(lambda: v.landing, COM_OF_LOSS_T + 1.0, "no landing after the host was lost")
        to_land = time.monotonic() - lost
        said = wait_for(conn, lambda m: "offboard lost" in m.text, "STATUSTEXT", 3.0)
        z0 = v.sim.state().pos[2]
        speed = touchdown_speed(v, 15.0)
        down = time.monotonic() - lost
        assert disarmed(conn, 10.0)
        assert said is not None and said.text.endswith("LAND")  # PX4's COM_OBL_RC_ACT 0 without RC: Land
        assert gw.poll() is None  # a lost host is not a stop: the gateway serves the next one
        print(f"host loss: landing after {to_land:.2f} s from z {z0:.2f} m, down after {down:.1f} s, "
              f"touchdown {speed:.3f} m/s")
        # PX4's offboard loss: COM_OF_LOSS_T after the host's last setpoint (up to 20 ms before the kill)
        assert COM_OF_LOSS_T - 0.1 < to_land < COM_OF_LOSS_T + 0.5
        assert speed < FALL_MPS, speed
        assert LOCKED not in [to for _, _, to in v.supervisor.transitions]
