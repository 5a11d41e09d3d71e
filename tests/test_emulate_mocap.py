"""--mocap zenoh: the vehicle flies only on ODOMETRY received over MAVLink, and publishes its true pose on zenoh."""

from __future__ import annotations

import json
import math
import os
import threading
import time

import pytest

os.environ["MAVLINK20"] = "1"  # before pymavlink (see test_vehicle_signing)
from emulate_harness import command, connect, start_emulator, wait_for  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from firmware_model.wire.ports import ports  # noqa: E402
from firmware_model.wire.zenoh_session import loopback_config_text, open_session  # noqa: E402

pytestmark = pytest.mark.integration

M = mavutil.mavlink


def _odometry(conn, n: float, e: float, d: float) -> None:
    nan21 = [math.nan] * 21
    conn.mav.odometry_send(int(time.monotonic() * 1e6), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, n, e, d,
                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, math.nan, math.nan, math.nan, nan21, nan21, 0,
                           M.MAV_ESTIMATOR_TYPE_VISION, 100)


def test_zenoh_mocap_mode_needs_odometry_to_arm_and_publishes_the_true_pose(tmp_path, instance):
    zport = ports(instance).fabric_host
    cfg = tmp_path / "zenoh.json5"
    cfg.write_text(loopback_config_text(listen=[f"tcp/127.0.0.1:{zport}"]))
    emu = start_emulator(instance, "--mocap", "zenoh", "--zenoh-config", str(cfg), speed=2.0)
    poses = []
    session = open_session(connect=[f"tcp/127.0.0.1:{zport}"], scouting=False)
    sub = session.declare_subscriber(f"mocap/cf{emu.sysid}/pose", lambda s: poses.append(json.loads(s.payload.to_bytes())))
    stop = threading.Event()
    try:
        conn = connect(emu)
        vision = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        status = wait_for(conn, lambda m: True, "SYS_STATUS", 3.0)
        assert not status.onboard_control_sensors_health & vision  # no external estimate yet
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
        time.sleep(0.5)
        assert poses, "no virtual mocap pose on zenoh"
        p = poses[-1]
        assert math.dist(p["pos"], (0.0, 0.0, 0.0)) < 0.01  # on the floor at the origin
        assert len(p["quat"]) == 4 and p["t"] > 0.0

        def stream():  # what the mocap bridge does: the pose, as NED ODOMETRY, at 50 Hz
            while not stop.is_set():
                _odometry(conn, 0.0, 0.0, -0.0)
                time.sleep(0.02)

        th = threading.Thread(target=stream, daemon=True)
        th.start()
        healthy = wait_for(conn, lambda m: m.onboard_control_sensors_health & vision, "SYS_STATUS", 3.0)
        assert healthy is not None
        assert command(conn, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        stop.set()
        th.join()
        conn.close()
    finally:
        stop.set()
        sub.undeclare()
        session.close()
        assert emu.stop() == 0
    rate = len(poses) / max(1e-9, poses[-1]["t"] - poses[0]["t"])
    assert 100.0 <= rate <= 140.0  # 120 Hz of vehicle time, the virtual OptiTrack
