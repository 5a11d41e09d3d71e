#!/usr/bin/env python3
"""MAVSDK's offboard position example (MAVSDK-Python examples/offboard_position_ned.py), on the native MAVSDK 4 API.

The flight is the original's, step for step: wait for a global position
estimate and home (the emulator's come from the lab geo-origin), arm, send
one setpoint, start offboard, fly four NED setpoints, stop offboard. The only change is the
connection: ``udpin://0.0.0.0:14540`` by default (PX4 SITL instance 0, or
`hil emulate`), or the URL given as the first argument (instance N listens on
14540+N). With mavsdk >= 4 the gRPC ``System().connect()`` became
``Mavsdk(...).add_any_connection()`` + ``first_autopilot()``, as in MAVSDK's
own v4 examples (py/mavsdk/examples/asyncio/takeoff_and_land.py).

Run it against the emulator (it flies 10 m: the field profile's fence, not the default 2 m room):

    hil emulate --profile examples/mavsdk_field.toml &  python examples/mavsdk_offboard_position_ned.py
"""

import asyncio
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def run():
    """ Does Offboard control using position NED coordinates. """

    connection_url = sys.argv[1] if len(sys.argv) > 1 else "udpin://0.0.0.0:14540"
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(connection_url)

    print("Waiting for drone to connect...")
    drone = await mavsdk.first_autopilot(timeout_s=20.0)
    if drone is None:
        print("No autopilot found")
        return 1
    print("-- Connected to drone!")
    action = ActionAsync(drone)
    offboard = OffboardAsync(drone)
    telemetry = TelemetryAsync(drone)

    print("Waiting for drone to have a global position estimate...")
    while True:
        health = await telemetry.health()
        if health.is_global_position_ok and health.is_home_position_ok:
            print("-- Global position estimate OK")
            break
        await asyncio.sleep(0.1)

    print("-- Arming")
    await action.arm()

    print("-- Setting initial setpoint")
    await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))

    print("-- Starting offboard")
    try:
        await offboard.start()
    except OffboardError as error:
        print(f"Starting offboard mode failed with error code: {error.result}")
        print("-- Disarming")
        await action.disarm()
        return 1

    print("-- Go 0m North, 0m East, -5m Down within local coordinate system")
    await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
    await asyncio.sleep(10)

    print("-- Go 5m North, 0m East, -5m Down within local coordinate system, turn to face East")
    await offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))
    await asyncio.sleep(10)

    print("-- Go 5m North, 10m East, -5m Down within local coordinate system")
    await offboard.set_position_ned(PositionNedYaw(5.0, 10.0, -5.0, 90.0))
    await asyncio.sleep(15)

    print("-- Go 0m North, 10m East, 0m Down within local coordinate system, turn to face South")
    await offboard.set_position_ned(PositionNedYaw(0.0, 10.0, 0.0, 180.0))
    await asyncio.sleep(10)

    print("-- Stopping offboard")
    try:
        await offboard.stop()
    except OffboardError as error:
        print(f"Stopping offboard mode failed with error code: {error.result}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(run()))
