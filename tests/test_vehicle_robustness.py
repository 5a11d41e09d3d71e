"""Hostile input: random bytes, truncated frames, bad CRCs and floods never crash the vehicle nor stall its loop."""

from __future__ import annotations

import os
import random
import socket
import threading
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink (see test_vehicle_signing)
from emulate_harness import command_with_retries, connect, start_emulator, wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

pytestmark = pytest.mark.integration

M = mavutil.mavlink
SPEED = 2.0


def _frames(sysid: int) -> list[bytes]:
    mav = mavlink2.MAVLink(None, srcSystem=250, srcComponent=1)
    return [
        mav.command_long_encode(sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.param_request_read_encode(sysid, 1, b"COM_OF_LOSS_T", -1).pack(mav),
        mav.set_position_target_local_ned_encode(0, sysid, 1, 1, 2552, 0, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.param_request_list_encode(sysid, 1).pack(mav),
    ]


def _attitude_stamps(conn, seconds: float) -> list[tuple[float, int]]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == conn.target_system:
            out.append((time.monotonic(), m.time_boot_ms))
    return out


def test_garbage_truncated_and_corrupt_frames_never_crash_the_vehicle(instance):
    emu = start_emulator(instance, speed=SPEED)
    rng = random.Random(4)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        conn = connect(emu)
        dest = ("127.0.0.1", emu.vehicle_port)
        good = _frames(emu.sysid)
        for _ in range(300):
            sock.sendto(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))), dest)  # noise
        for f in good * 20:
            cut = rng.randrange(1, len(f))
            sock.sendto(f[:cut], dest)  # truncated
            bad = bytearray(f)
            bad[-1] ^= 0xFF
            sock.sendto(bytes(bad), dest)  # wrong CRC
            sock.sendto(b"\xfd" + bytes([255, 0, 0, 0, 0, 0, 0, 0, 0]), dest)  # v2 magic, absurd length
            sock.sendto(f[:cut] + good[0], dest)  # a frame glued behind a truncated one
        # the kernel drops what overflows the socket buffer; a client retrying (as MAVSDK does) gets through
        assert command_with_retries(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        assert wait_for(conn, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "HEARTBEAT", 3.0) is not None
        conn.close()
    finally:
        sock.close()
        assert emu.stop() == 0
    api = emu.stderr.split("api in ")[1]
    assert int(api.split("bad ")[1].split()[0]) > 300  # counted as bad frames, not messages


def test_flood_of_valid_messages_does_not_stall_the_control_loop(instance):
    emu = start_emulator(instance, speed=SPEED)
    stop = threading.Event()
    sent = [0]

    def flood():
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        frames = _frames(emu.sysid)
        dest = ("127.0.0.1", emu.vehicle_port)
        while not stop.is_set():
            for f in frames:
                try:
                    sock.sendto(f, dest)
                    sent[0] += 1
                except OSError:
                    pass
        sock.close()

    try:
        conn = connect(emu)
        quiet = _attitude_stamps(conn, 1.0)
        th = threading.Thread(target=flood, daemon=True)
        th.start()
        time.sleep(0.2)
        flooded = _attitude_stamps(conn, 2.0)
        stop.set()
        th.join()
        ack = command_with_retries(conn, M.MAV_CMD_REQUEST_MESSAGE, 148)  # answered as soon as the flood ends
        conn.close()
    finally:
        stop.set()
        assert emu.stop() == 0
    assert sent[0] > 5000
    assert ack == M.MAV_RESULT_ACCEPTED
    def vehicle_rate(stamps):  # vehicle seconds per host second, as recorded in the telemetry itself
        (w0, t0), (w1, t1) = stamps[0], stamps[-1]
        return (t1 - t0) / 1000.0 / (w1 - w0)

    for stamps in (quiet, flooded):
        # the 50 Hz stream kept flowing in vehicle time: no stall of the loop shows as a gap in time_boot_ms
        gaps = [b[1] - a[1] for a, b in zip(stamps, stamps[1:])]
        assert max(gaps) <= 250, f"telemetry gap of {max(gaps)} ms vehicle time"
    # the flood does not slow the vehicle's clock against the same machine's quiet run (a shared, loaded
    # 2-core host makes the absolute rate vary; the ratio is what a flood would change)
    assert vehicle_rate(flooded) >= 0.5 * vehicle_rate(quiet)
    assert "loop late p50" in emu.stderr, emu.stderr
    print(emu.stderr.strip(), f"flood datagrams sent: {sent[0]}")
