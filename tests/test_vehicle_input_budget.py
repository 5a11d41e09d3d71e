"""The emulator handles every command it has read (issue 14): a per-cycle input budget defers, never drops.

Before: messages already read from the socket were thrown away when the 0.5 ms budget of a
cycle ran out: of 320 commands sent in bursts of 16, 147 were never answered.
"""

from __future__ import annotations

import os
import signal
import socket
import time

import pytest

os.environ["MAVLINK20"] = "1"
from emulate_harness import connect, send_setpoint, start_emulator, wait_ack  # noqa: E402
from firmware_model.wire.px4 import Px4Mode  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

pytestmark = pytest.mark.integration

M = mavlink2


def test_every_command_of_bursts_of_16_is_answered(instance):
    emu = start_emulator(instance, speed=5.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    mav = M.MAVLink(None, srcSystem=245, srcComponent=190)
    acks = [0]

    def drain(seconds: float, until: int | None = None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and acks[0] != until:
            try:
                data = sock.recv(4096)
            except socket.timeout:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                    acks[0] += 1

    try:
        sent = 0
        for burst in range(20):
            for k in range(16):
                n = burst * 16 + k
                # REQUEST_MESSAGE HEARTBEAT; param7 (response target) 0 = the asker; params 2..6 unused:
                # param2 carries n so every command is distinct (no retry de-duplication)
                frame = mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                M.MAVLINK_MSG_ID_HEARTBEAT, float(n), 0, 0, 0, 0, 0).pack(mav)
                sock.sendto(frame, ("127.0.0.1", emu.vehicle_port))
                sent += 1
            drain(0.02)
        drain(60.0, until=320)  # a starved emulator answers late, not never: wait for the answers, not 2 s
    finally:
        sock.close()
        assert emu.stop() == 0
    assert sent == 320
    read = int(emu.stderr.split("api in ")[1].split()[0])
    assert read == 320 and acks[0] == 320  # every command the emulator read was answered


def test_a_command_between_two_waiting_setpoints_is_handled_after_the_first(instance):
    """Setpoint, OFFBOARD, setpoint, read in one cycle: the switch sees the first setpoint, as it was sent.

    MAVSDK's offboard example sends its first setpoint and at once asks for OFFBOARD; its 20 Hz stream
    sends the next 50 ms later. An emulator that read all three together (a busy machine: CI, 2 cores)
    coalesced the first setpoint into the third, so the switch came before any setpoint and was refused
    ("no offboard setpoint stream"). Here the three wait in the socket while the emulator is stopped.
    """
    emu = start_emulator(instance)
    conn = connect(emu)
    try:
        main, sub = Px4Mode.OFFBOARD.value
        os.kill(emu.proc.pid, signal.SIGSTOP)
        try:
            send_setpoint(conn, 0.0, 0.0, -1.0)
            conn.mav.command_long_send(emu.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(main), int(sub), 0, 0, 0, 0)
            send_setpoint(conn, 0.0, 0.0, -1.0)
        finally:
            os.kill(emu.proc.pid, signal.SIGCONT)
        result = wait_ack(conn, M.MAV_CMD_DO_SET_MODE, timeout=5.0)
    finally:
        conn.close()
        assert emu.stop() == 0
    assert result == M.MAV_RESULT_ACCEPTED
