"""A lab script on MAVSDK-Python's gRPC generation (3.x: `from mavsdk import System`, its bundled mavsdk_server).

Run by tests/test_mavsdk_grpc.py with the Python of a venv of its own (`make test` builds .venv/mavsdk3 with
mavsdk==3.17.4; the project's venv has the native 4.x binding, a different API under the same name). It does
what that generation's stock examples do, in their order and with their calls: connect and wait for the
connection (every example), firmware_version, the telemetry health wait of takeoff_and_land, a parameter
read and write (params), arm, takeoff, an offboard position setpoint (offboard_position_ned), land and wait
for the disarm. Vehicle seconds are divided by SPEED (the emulator runs sped up).

    python mavsdk3_client.py API_PORT GRPC_PORT SPEED  ->  one JSON object on stdout
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import time

from mavsdk import System
from mavsdk.offboard import PositionNedYaw


async def _first(stream, predicate, timeout_s: float, what: str):
    """Return the first item of an async telemetry stream that satisfies ``predicate``, within ``timeout_s``."""
    async def scan():
        async for item in stream:
            if predicate(item):
                return item
    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise SystemExit(f"error: no {what} within {timeout_s:g} s") from None


async def fly(api_port: int, grpc_port: int, speed: float) -> dict:
    drone = System(port=grpc_port)
    await drone.connect(system_address=f"udpin://0.0.0.0:{api_port}")
    out: dict = {}
    await _first(drone.core.connection_state(), lambda s: s.is_connected, 20.0, "connection")
    ver = await drone.info.get_version()
    out["flight_sw"] = [ver.flight_sw_major, ver.flight_sw_minor, ver.flight_sw_patch]
    health = await _first(drone.telemetry.health(),
                          lambda h: h.is_local_position_ok and h.is_home_position_ok and h.is_armable, 10.0,
                          "armable health")
    out["global_ok"] = health.is_global_position_ok
    out["takeoff_alt"] = await drone.param.get_param_float("MIS_TAKEOFF_ALT")
    # PX4 takes OFFBOARD only on a setpoint younger than COM_OF_LOSS_T vehicle seconds: at SPEED x that is
    # 1/SPEED host s, less than this script's stream may pause on a busy machine; a lab sets it the same way
    await drone.param.set_param_float("COM_OF_LOSS_T", speed * 1.0)
    out["of_loss_t"] = await drone.param.get_param_float("COM_OF_LOSS_T")
    await drone.action.arm()
    await drone.action.takeoff()
    await _first(drone.telemetry.position_velocity_ned(), lambda pv: pv.position.down_m < -0.9, 20.0, "takeoff")
    await asyncio.sleep(2.0 / speed)
    out["after_takeoff_down"] = (await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5.0,
                                               "position")).position.down_m
    target = (0.3, 0.5, -1.2)  # NED m
    await drone.offboard.set_position_ned(PositionNedYaw(*target, 0.0))
    await asyncio.sleep(0.1)
    await drone.offboard.start()
    out["offboard_mode"] = str(await _first(drone.telemetry.flight_mode(), lambda m: m.name == "OFFBOARD", 5.0,
                                            "OFFBOARD mode"))
    await asyncio.sleep(6.0 / speed)
    errors = []
    end = time.monotonic() + 2.0 / speed
    async for pv in drone.telemetry.position_velocity_ned():
        p = pv.position
        errors.append(math.dist((p.north_m, p.east_m, p.down_m), target))
        if time.monotonic() > end:
            break
    out["hold_error_max"] = max(errors)
    out["hold_samples"] = len(errors)
    await drone.offboard.stop()
    await drone.action.land()
    await _first(drone.telemetry.armed(), lambda armed: not armed, 30.0, "disarm after landing")
    out["final_down"] = (await _first(drone.telemetry.position_velocity_ned(), lambda pv: True, 5.0,
                                       "position")).position.down_m
    return out


if __name__ == "__main__":
    api, grpc, spd = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    print(json.dumps(asyncio.run(asyncio.wait_for(fly(api, grpc, spd), 90.0))), flush=True)
