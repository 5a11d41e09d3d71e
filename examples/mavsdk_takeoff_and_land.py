#!/usr/bin/env python3
"""MAVSDK's takeoff-and-land example (MAVSDK-Python examples/takeoff_and_land.py), on the native MAVSDK 4 API.

Step for step the original: connect, wait for a global position estimate
and a home position (what PX4 SITL's simulated GPS gives; `hil emulate`
gives both from the lab geo-origin), arm, take off, wait 10 s, land. The only
change is the connection: ``udpin://0.0.0.0:14540`` by default, or the URL
given as the first argument; with mavsdk >= 4 the gRPC ``System().connect()``
became ``Mavsdk(...).add_any_connection()`` + ``first_autopilot()`` and the
health stream is polled. (The gRPC original runs unchanged against `hil
emulate` with mavsdk 3.)

Run it against the emulator:  hil emulate &  python examples/mavsdk_takeoff_and_land.py
"""

import asyncio
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


async def run():
    connection_url = sys.argv[1] if len(sys.argv) > 1 else "udpin://0.0.0.0:14540"
    mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await mavsdk.add_any_connection(connection_url)

    print("Waiting for drone to connect...")
    drone = await mavsdk.first_autopilot(timeout_s=20.0)
    if drone is None:
        print("No autopilot found")
        return 1
    print("-- Connected to drone!")
    action, telemetry = ActionAsync(drone), TelemetryAsync(drone)

    print("Waiting for drone to have a global position estimate...")
    while True:
        health = await telemetry.health()
        if health.is_global_position_ok and health.is_home_position_ok:
            print("-- Global position estimate OK")
            break
        await asyncio.sleep(0.1)

    print("-- Arming")
    await action.arm()

    print("-- Taking off")
    await action.takeoff()

    await asyncio.sleep(10)

    print("-- Landing")
    await action.land()
    return 0


if __name__ == "__main__":
    sys.exit(asyncio.run(run()))
