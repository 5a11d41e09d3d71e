"""A lossy, slow link (issue 14): 20 % loss each way and 50 ms latency must not abort a flight at arming.

Before: one arming command got 3 tries of 0.5 s and the armed flag 3 s; at 20 % loss each way a
command gives up 4.7 % of the time, so sessions aborted at arming. The vehicle is reached by URL
(as a real one), the emulator injects the faults.
"""

from __future__ import annotations

import json
import re
import subprocess

import pytest
from fly_support import ROOT, TRIAL, Running, assert_valid_run_dir, env, hil, roomy_profile

from firmware_model.wire.ready import EMULATE_READY
from hil.fly.children import emulator_argv
from hil.rundir.params import LIST_TIMEOUT_S
from hil.session.outcome import Timeouts
from hil.vehicle.client import ACK_TIMEOUT_S, ACK_TRIES


@pytest.mark.unit
def test_commands_and_arming_wait_long_enough_for_a_lossy_link():
    exchange_fails = 1 - 0.8 * 0.8  # 20 % loss each way
    assert exchange_fails ** ACK_TRIES < 0.003 and ACK_TRIES * ACK_TIMEOUT_S >= 3.0
    for bound in (Timeouts().arm_s, Timeouts().offboard_confirm_s):  # 1 Hz heartbeats at 20 % loss
        assert bound > 3.0 and 0.2 ** bound < 1e-6


@pytest.mark.e2e
def test_a_session_over_20_percent_loss_and_50_ms_latency_completes(tmp_path, instance):
    # not in lockstep: the injected latency is counted in vehicle time, so a vehicle held for its host would hold
    # its delayed datagrams too, and a 50 ms link is behind by 0.1 s of round trip on every frame (seen: the
    # host's estimate failsafe fired); firmware_model/px4/lockstep.py
    emu = subprocess.Popen(emulator_argv(instance=instance, speed=4.0, extra=("--loss", "0.2", "--latency-ms", "50")),
                           cwd=ROOT, env=env(), stdin=subprocess.DEVNULL,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert emu.stdout.readline().startswith(EMULATE_READY)
        out = tmp_path / "run"
        # the subject is the link, not the estimate failsafe: beside two busy loops the host's own monitor once
        # judged the estimate 0.2 s old (the default mocap_timeout_s) while the host was starved of CPU
        with Running(hil("fly", TRIAL, "--vehicle", f"udpin:0.0.0.0:{14540 + instance}", "--out", str(out),
                         "--profile", roomy_profile(tmp_path))) as run:
            code, _, stderr = run.finish(150)
    finally:
        emu.terminate()
        emu.wait(10)
    assert code == 0, stderr
    assert assert_valid_run_dir(out)["fly"]["result"] == "completed"
    # the parameter list is read whole before arming, its lost answers asked for again: before, the gaps were
    # asked for once, the list stayed incomplete and arming waited the whole 10 s timeout, every session
    params = json.loads((out / "params.json").read_text())
    assert params["complete"] and len(params["params"]) == params["count"], {k: params[k] for k in ("complete", "count")}
    arm, pre = (float(re.search(rf"fly: {p} \(host \+([\d.]+) s", stderr).group(1)) for p in ("arm", "preflight"))
    assert arm - pre < LIST_TIMEOUT_S, stderr


@pytest.mark.integration
def test_arming_survives_three_lost_exchanges_in_a_row():
    """Deterministic worst case of the lossy link: a vehicle that hears the first 3 ARMs only on the 4th answers."""
    import os
    import socket
    import threading

    os.environ["MAVLINK20"] = "1"
    from pymavlink.dialects.v20 import common as mavlink2

    from hil.vehicle.client import MavlinkClient

    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.settimeout(0.05)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    arms = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                data, addr = vehicle.recvfrom(2048)
            except socket.timeout:
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG" and m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
                    arms.append(m)
                    if len(arms) > 3:  # the first three are "lost"
                        vehicle.sendto(mav.command_ack_encode(m.command, 0, 0, 0, 255, 190).pack(mav), addr)

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    client = MavlinkClient(f"udpout:127.0.0.1:{vehicle.getsockname()[1]}")
    client.conn.target_system = client.conn.target_component = 1
    try:
        assert client.arm(True) == 0  # MAV_RESULT_ACCEPTED on the 4th send (before: FlightAborted after 3)
    finally:
        stop.set()
        th.join(2)
        client.close()
        vehicle.close()
    assert len(arms) == 4
