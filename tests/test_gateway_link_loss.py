"""`hil gateway` losing either side mid-flight (issue 21): the MAVLink host (offboard loss: it lands) and the radio
to the Crazyflie (the Crazyflie's own watchdog underneath; the gateway stops sending and lands once it hears it
again, never resuming the old setpoints)."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest
from emulate_harness import wait_for
from gateway_support import FALL_MPS, disarmed, gateway, moving_target_host, radio, take_off, touchdown_speed, until

from firmware_model.crtp.supervisor import FLYING, FREE_FALL, LEVEL_OUT, LOCKED
from firmware_model.gateway.stack import LINK_LOST_S
from firmware_model.wire.ports import ports
from firmware_model.wire.px4 import Px4Mode

pytestmark = [pytest.mark.integration, pytest.mark.slow]

COM_OF_LOSS_T = 1.0  # s, the vehicle's default (docs/CONTRACT.md, Offboard loss)
TICK_S = 0.005  # s, the emulated Crazyflie's commander tick: its watchdog acts on a tick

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


def _record_heights(v, seconds: float) -> tuple[threading.Thread, list[tuple[float, float]]]:
    """Start sampling (vehicle s, true z m) every 10 ms for ``seconds``; return the thread and the samples."""
    out: list[tuple[float, float]] = []

    def run() -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out.append((v.t, v.sim.state().pos[2]))
            time.sleep(0.01)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, out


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
        # PX4's offboard loss: COM_OF_LOSS_T after the host's last setpoint (up to 20 ms before the kill), not
        # sooner; later only by what a busy machine delays the gateway's tick (measured 0.96-0.99 s when idle)
        assert COM_OF_LOSS_T - 0.1 < to_land < COM_OF_LOSS_T + 1.5
        assert speed < FALL_MPS, speed
        assert LOCKED not in [to for _, _, to in v.supervisor.transitions]


@pytest.fixture
def flying_behind_a_radio(instance, tmp_path):
    """Yield (radio, server, gateway, connection, host stop event) with the vehicle in OFFBOARD on a host that
    streams a moving target at 50 Hz until told to stop (it does not know the radio's state)."""
    with radio(instance) as r, gateway(instance, str(tmp_path), crazyflie=r.uri) as (server, gw, conn):
        take_off(conn, server.vehicle)
        with moving_target_host(conn, 0.3, 0.2, 0.2) as done:
            time.sleep(1.5)
            yield r, server, gw, conn, done


def _link_lines(gw) -> tuple[list[str], list[str]]:
    """Stop the gateway (on the ground) and return its stderr lines about the link: (lost, back)."""
    gw.send_signal(signal.SIGTERM)
    assert gw.wait(15) == 0
    lines = gw.stderr.read().splitlines()
    print("\n".join(ln for ln in lines if "Crazyflie link" in ln))
    return [ln for ln in lines if "link lost" in ln], [ln for ln in lines if "link back" in ln]


def test_a_short_radio_loss_is_reported_once_and_the_crazyflie_lands_when_heard_again(flying_behind_a_radio):
    r, server, gw, conn, host = flying_behind_a_radio
    v = server.vehicle
    cut = r.cut()
    time.sleep(1.2)  # out of range: past the gateway's 0.5 s and the Crazyflie's 500 ms level-out, not its 2 s
    back = r.restore()
    during = [p for p in r.sent if cut <= p.t < back]
    last_low = max((p.t for p in during if p.low_level), default=cut)
    # the gateway stops at LINK_LOST_S (measured 0.50 s when idle); a starved gateway tick may be a little late
    assert last_low - cut < LINK_LOST_S + 0.4, f"setpoints sent {last_low - cut:.2f} s into the loss"
    states = [to for t, _, to in v.supervisor.transitions]
    assert LEVEL_OUT in states, v.supervisor.transitions[-4:]  # the firmware's 500 ms rule, underneath
    until(lambda: v.landing, 1.0, "not landing once the radio was back")
    to_land = time.monotonic() - back
    speed = touchdown_speed(v, 15.0)
    after = [p for p in r.sent if p.t >= back]
    print(f"short radio loss: last setpoint {last_low - cut:.2f} s into it, landing {to_land:.2f} s after the "
          f"radio was back, touchdown {speed:.3f} m/s")
    assert speed < FALL_MPS, speed
    assert disarmed(conn, 10.0)
    # the host streamed on all along: none of its setpoints went to the Crazyflie again
    assert not [p for p in after if p.low_level and p.kind != 0], "old setpoints resumed"  # 0: stop (disarm)
    assert LOCKED not in [to for _, _, to in v.supervisor.transitions]
    host.set()
    lost, back = _link_lines(gw)
    assert len(lost) == 1 and len(back) == 1, (lost, back)
    assert "locked" not in back[0]


def test_a_long_radio_loss_stops_the_crazyflie_by_its_own_watchdog_and_nothing_resumes(flying_behind_a_radio):
    r, server, gw, conn, host = flying_behind_a_radio
    v = server.vehicle
    r.cut()
    stamp = v.low.setpoint.stamp  # vehicle s: the last setpoint the Crazyflie heard (read at once: it ages now)
    th, heights = _record_heights(v, 3.0)
    impact = touchdown_speed(v, 4.0)  # the firmware's rule with no radio: the motors stop where it is
    until(lambda: v.supervisor.state == LOCKED, 1.0, "not locked after the watchdog's shutdown")
    assert v.low.setpoint.stamp == stamp and not v.sim.armed
    seen = {to: t for t, _, to in v.supervisor.transitions if t > stamp}
    level, free = seen[LEVEL_OUT] - stamp, seen[FREE_FALL] - stamp
    th.join(5)
    held = [z for t, z in heights if stamp + 0.5 < t < stamp + 2.0]
    print(f"long radio loss: level out {level:.3f} s, motors off {free:.3f} s after the last setpoint; "
          f"z {min(held):.2f}..{max(held):.2f} m while levelled; impact {impact:.2f} m/s")
    assert 0.5 < level <= 0.5 + TICK_S + 1e-6  # COMMANDER_WDT_TIMEOUT_STABILIZE: "> 500 ms", on a tick
    assert 2.0 < free <= 2.0 + TICK_S + 1e-6  # COMMANDER_WDT_TIMEOUT_SHUTDOWN: motors off, then Locked
    assert min(held) > 0.6  # levelled out holding its height ("Keep Z as it is"), not descending
    back = r.restore()
    assert disarmed(conn, 10.0)
    time.sleep(0.5)
    after = [p for p in r.sent if p.t >= back]
    assert not [p for p in after if p.low_level and p.kind != 0], "old setpoints resumed"  # 0: stop (disarm)
    assert v.supervisor.state == LOCKED and not v.sim.armed  # the firmware's rule: locked until a power cycle
    assert FLYING not in [to for t, _, to in v.supervisor.transitions if t > seen[FREE_FALL]]
    host.set()
    lost, back_lines = _link_lines(gw)
    assert len(lost) == 1 and len(back_lines) == 1, (lost, back_lines)
    assert "supervisor locked" in back_lines[0]  # why the next session cannot arm, said when it is known
