"""`hil emulate --lockstep`: a host that falls behind in OFFBOARD stops vehicle time; one that is gone does not.

Both vehicles fly the same script in one run, side by side on their own instances: the host streams setpoints,
then stands still for 0.6 s of wall time (a starved host), then streams again, then stops for good. At 5x the
0.6 s are 3 s of vehicle time, past COM_OF_LOSS_T (1 s): the vehicle without lockstep lands on its offboard-loss
failsafe; the one in lockstep waits, never more than LEAD_S ahead of the newest setpoint, and stays in OFFBOARD.
When the host is gone for good, the one in lockstep waits WAIT_S of wall time, then runs on and lands by the same
failsafe: lockstep never takes a failsafe away.
"""

from __future__ import annotations

import math
import time

import pytest
from emulate_harness import command, connect, send_setpoint, set_mode, start_emulator, wait_for
from instances import held_instance
from pymavlink import mavutil

from firmware_model.px4.lockstep import LEAD_S, WAIT_S
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.integration

M = mavutil.mavlink
SPEED = 5.0
TARGET = (0.1, 0.0, -1.0)  # NED: 1 m up
PAUSE_S = 0.6  # s of wall time the host stands still: 3 s of vehicle time at 5x


class Watch:
    """What a host hears of its vehicle: the newest vehicle time (ATTITUDE) and mode (HEARTBEAT)."""

    def __init__(self, conn) -> None:
        self.conn, self.t_ms, self.mode = conn, 0, 0

    def listen(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            m = self.conn.recv_match(blocking=True, timeout=left)
            if m is None or m.get_srcSystem() != self.conn.target_system:
                continue
            if m.get_type() == "ATTITUDE":
                self.t_ms = max(self.t_ms, m.time_boot_ms)
            elif m.get_type() == "HEARTBEAT":
                self.mode = m.custom_mode

    def stream(self, seconds: float) -> None:
        """Send the setpoint at 30 Hz of vehicle time for ``seconds`` of wall time (the host as `hil fly` is)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            send_setpoint(self.conn, *TARGET)
            self.listen(1.0 / 30.0 / SPEED)


def _into_offboard(conn) -> Watch:
    assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(conn, M.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == M.MAV_RESULT_ACCEPTED
    assert wait_for(conn, lambda m: m.custom_mode == Px4Mode.HOLD.custom_mode, "HEARTBEAT", 10.0) is not None
    watch = Watch(conn)
    watch.stream(0.2)
    assert set_mode(conn, Px4Mode.OFFBOARD) == M.MAV_RESULT_ACCEPTED
    watch.stream(0.5)
    return watch


def test_a_host_that_stands_still_stops_the_vehicle_in_lockstep_and_lands_it_without():
    with held_instance() as n_plain, held_instance() as n_lock:
        plain = start_emulator(n_plain, speed=SPEED)
        lock = start_emulator(n_lock, "--lockstep", speed=SPEED)
        try:
            watches = [_into_offboard(connect(e)) for e in (plain, lock)]
            before = [w.t_ms for w in watches]
            for w in watches:  # the host stands still: it only listens
                w.listen(PAUSE_S / 2)
            stood = [w.t_ms - b for w, b in zip(watches, before, strict=True)]
            for w in watches:
                w.stream(0.5)
            modes_after_pause = [w.mode for w in watches]
            gone_at = [w.t_ms for w in watches]
            t_gone = time.monotonic()
            landed = [None, None]
            while time.monotonic() - t_gone < WAIT_S + 3.0 and landed[1] is None:  # the host is gone for good
                for i, w in enumerate(watches):
                    w.listen(0.05)
                    if landed[i] is None and w.mode == Px4Mode.LAND.custom_mode:
                        landed[i] = time.monotonic() - t_gone
            wall_to_land = landed[1]
            vehicle_to_land_s = (watches[1].t_ms - gone_at[1]) / 1000.0
        finally:
            plain.stop()
            lock.stop()
    # without lockstep the host's 0.6 s of standing still were 3 s of vehicle time: the failsafe landed it
    assert stood[0] / 1000.0 > 1.0, stood
    assert modes_after_pause[0] == Px4Mode.LAND.custom_mode
    # in lockstep vehicle time stood within LEAD_S (and a telemetry period) of the newest setpoint, still OFFBOARD
    assert stood[1] / 1000.0 <= LEAD_S + 0.05, stood
    assert modes_after_pause[1] == Px4Mode.OFFBOARD.custom_mode
    assert "lockstep waited" in lock.stderr and "lockstep waited 0 times" not in lock.stderr, lock.stderr
    # a host gone for good: waited for WAIT_S of wall time, then its own failsafe landed it (COM_OF_LOSS_T 1 s)
    assert wall_to_land is not None and WAIT_S <= wall_to_land <= WAIT_S + 2.0, wall_to_land
    assert vehicle_to_land_s >= 1.0, vehicle_to_land_s
