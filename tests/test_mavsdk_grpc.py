"""MAVSDK-Python's gRPC generation (3.17, with its own mavsdk_server) flies the emulated vehicle.

`pip install mavsdk` now gives the native 4.x binding (tests/test_emulate_mavsdk.py); a lab's scripts written
for 3.x run on `mavsdk<4` (or its successor, mavsdk-grpc), whose System talks gRPC to the bundled
mavsdk_server, another MAVLink stack between the script and the vehicle. The two cannot share a venv (one
import name), so `make test` builds .venv/mavsdk3 with mavsdk==3.17.4 and this runs tests/mavsdk3_client.py
there, against `hil emulate` over real UDP.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from emulate_harness import start_emulator

pytestmark = pytest.mark.integration

PYTHON3 = Path(os.environ.get("KICKFLIGHT_MAVSDK3_PYTHON", Path(sys.prefix) / "mavsdk3" / "bin" / "python"))
CLIENT = Path(__file__).with_name("mavsdk3_client.py")
GRPC_BASE = 50100  # mavsdk_server's gRPC port, + the instance (its default 50051 would collide between workers)
SPEED = 4.0


def test_a_mavsdk_3_script_connects_arms_takes_off_flies_offboard_and_lands(instance):
    if not PYTHON3.is_file():
        pytest.fail(f"no MAVSDK 3.x venv at {PYTHON3.parent.parent}: run `make test` (it builds one) or set "
                    "KICKFLIGHT_MAVSDK3_PYTHON")
    emu = start_emulator(instance, speed=SPEED)
    try:
        run = subprocess.run([str(PYTHON3), "-W", "ignore::FutureWarning", str(CLIENT), str(emu.api_port),
                              str(GRPC_BASE + instance), str(SPEED)], capture_output=True, text=True, timeout=120)
    finally:
        assert emu.stop() == 0
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["flight_sw"][0] == 1  # PX4 v1.x, as the vehicle's AUTOPILOT_VERSION says
    assert out["global_ok"] is True and out["takeoff_alt"] == pytest.approx(1.0)
    assert out["of_loss_t"] == pytest.approx(SPEED)  # the write was applied and read back through mavsdk_server
    assert out["after_takeoff_down"] == pytest.approx(-1.0, abs=0.08)  # MIS_TAKEOFF_ALT above home
    assert out["offboard_mode"] == "OFFBOARD"
    assert out["hold_samples"] > 10 and out["hold_error_max"] < 0.05
    assert out["final_down"] == pytest.approx(0.0, abs=0.02)  # landed and disarmed on the floor
