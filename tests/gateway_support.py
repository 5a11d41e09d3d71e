"""`hil gateway` in front of the in-process emulated Crazyflie: start it, fly it, measure the touchdown."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import time

from crtp_support import crtp_server
from emulate_harness import RCVBUF_BYTES, command, wait_for
from pymavlink import mavutil

from firmware_model.wire.ports import ports
from firmware_model.wire.ready import GATEWAY_READY
from hil.fly.children import gateway_argv

M = mavutil.mavlink
NAN = float("nan")
FALL_MPS = 0.5  # touchdown faster than this is a fall (issue 21: 3.9 m/s when SIGTERM cut the motors at 1 m)


@contextlib.contextmanager
def gateway(instance: int, cache: str, listen: bool = True):
    """Yield (CRTP server, gateway process, pymavlink connection or None) for a gateway in front of the emulator."""
    with crtp_server(instance) as server:
        gw = subprocess.Popen(gateway_argv(crazyflie=ports(instance).crtp_uri, instance=instance,
                                           extra=["--cache", cache]),
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        conn = None
        try:
            assert gw.stdout.readline().startswith(GATEWAY_READY)
            if not listen:
                yield server, gw, None
                return
            conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports(instance).api_target}", source_system=245,
                                              source_component=190, dialect="common")
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)  # the test reads it in bursts
            assert conn.wait_heartbeat(timeout=10) is not None
            conn.target_system, conn.target_component = 1 + instance, 1
            yield server, gw, conn
        finally:
            if conn is not None:
                conn.close()
            if gw.poll() is None:
                gw.send_signal(signal.SIGINT)
                gw.send_signal(signal.SIGINT)
            gw.wait(10)


def until(cond, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, what
        time.sleep(0.005)


def take_off(conn, v) -> None:
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[NAN] * 7) == M.MAV_RESULT_ACCEPTED
    until(lambda: v.sim.state().pos[2] > 0.9, 15.0, "no takeoff to 1 m")


def touchdown_speed(v, timeout_s: float) -> float:
    """Return the largest downward speed (m/s, truth) within the last 5 cm above the floor before it touches down."""
    ground = v.sim.params.ground_z
    end, fastest = time.monotonic() + timeout_s, 0.0
    while time.monotonic() < end:
        st = v.sim.state()
        if st.pos[2] - ground < 0.05:
            fastest = max(fastest, -st.vel[2])
        if st.pos[2] - ground < 0.002:
            return fastest
        time.sleep(0.002)
    raise AssertionError(f"not down within {timeout_s:g} s: z = {v.sim.state().pos[2]:.2f} m")


def disarmed(conn, timeout_s: float) -> bool:
    hb = wait_for(conn, lambda m: m.get_srcComponent() == 1 and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                  "HEARTBEAT", timeout_s)
    return hb is not None
