"""MAVLink 2 signing: with --signing-key the vehicle signs what it sends and takes only correctly signed, fresh messages."""

from __future__ import annotations

import os

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink: a v1 mavutil would rebuild its codec (and drop signing) on the first v2 frame
from pymavlink import mavutil  # noqa: E402

from emulate_harness import command, start_emulator, wait_ack, wait_for

pytestmark = pytest.mark.integration  # starts processes or opens sockets: `make test-fast` skips it

M = mavutil.mavlink
KEY = bytes(range(32))


def _conn(emu, key: bytes | None):
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{emu.api_port}", source_system=245, source_component=190)
    if key is not None:
        c.setup_signing(key, sign_outgoing=True)
    c.target_system, c.target_component = emu.sysid, 1
    c.recv_match(blocking=True, timeout=3)  # udpin learns where the vehicle is from its first datagram
    assert c.clients
    return c


def test_signed_vehicle_takes_only_signed_fresh_commands_and_signs_its_own(tmp_path, instance):
    key_file = tmp_path / "key.hex"
    key_file.write_text(KEY.hex() + "\n")
    emu = start_emulator(instance, "--signing-key", str(key_file), speed=2.0)
    try:
        signed = _conn(emu, KEY)
        hb = wait_for(signed, lambda m: True, "HEARTBEAT", 5.0)
        assert hb is not None and hb._signed  # verified against our key by pymavlink
        assert command(signed, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
        # a recorded signed frame sent again is a replay: dropped, no answer
        frame = signed.mav.command_long_encode(emu.sysid, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                               M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0).pack(signed.mav)
        signed.write(frame)
        assert wait_ack(signed, M.MAV_CMD_REQUEST_MESSAGE, 2.0) == M.MAV_RESULT_ACCEPTED
        signed.write(frame)
        assert wait_ack(signed, M.MAV_CMD_REQUEST_MESSAGE, 0.7) is None
        signed.close()

        unsigned = _conn(emu, None)
        assert command(unsigned, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.8) is None
        unsigned.close()
        wrong = _conn(emu, os.urandom(32))
        assert command(wrong, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.8) is None
        wrong.close()
    finally:
        assert emu.stop() == 0
    # the refusals were signature refusals (unsigned, forged, replayed), counted on the stop line
    badsig = int(emu.stderr.split("api in ")[1].split("badsig ")[1].split(";")[0].split()[0])
    assert badsig >= 3
