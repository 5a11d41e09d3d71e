"""What MAVSDK's examples gate on: a global position, a home and the autopilot's version, from the lab geo-origin."""

from __future__ import annotations

import asyncio
import csv
import math

import pytest
from emulate_harness import run_example_sped_up, start_emulator
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from firmware_model.px4.geo import PX4_SITL_HOME, GeoOrigin, project

pytestmark = pytest.mark.integration
LAB = GeoOrigin(52.0116, 4.3571, 1.5)  # a lab in Delft, 1.5 m above sea level


async def _ask(port: int) -> dict:
    # the context destroys the instance (its Systems first) on a failure too: no abort at collection
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        telem, info = TelemetryAsync(drone), InfoAsync(drone)
        for _ in range(100):
            health = await telem.health()
            if health.is_global_position_ok and health.is_home_position_ok:
                break
            await asyncio.sleep(0.05)
        out = {"health": health, "position": await telem.position(), "home": await telem.home(),
               "version": await info.get_version()}
    return out


def test_global_position_and_home_come_from_the_profile_geo_origin(tmp_path, instance):
    profile = tmp_path / "lab.toml"
    profile.write_text(f"[geo]\norigin = [{LAB.lat_deg}, {LAB.lon_deg}, {LAB.alt_m}]\n")
    emu = start_emulator(instance, "--profile", str(profile), speed=5.0)
    try:
        got = asyncio.run(asyncio.wait_for(_ask(emu.api_port), 60.0))
    finally:
        assert emu.stop() == 0
    assert got["health"].is_global_position_ok and got["health"].is_home_position_ok
    home, pos = got["home"], got["position"]
    assert home.latitude_deg == pytest.approx(LAB.lat_deg, abs=1e-7)
    assert home.longitude_deg == pytest.approx(LAB.lon_deg, abs=1e-7)
    assert home.absolute_altitude_m == pytest.approx(LAB.alt_m, abs=0.01)  # on the lab floor
    north, east = project(LAB, pos.latitude_deg, pos.longitude_deg)
    assert math.hypot(north, east) < 0.05 and pos.relative_altitude_m == pytest.approx(0.0, abs=0.05)
    v = got["version"]
    assert (v.flight_sw_major, v.flight_sw_minor) == (1, 15)  # the PX4 release emulated


def test_default_geo_origin_is_px4_sitl_home(instance):
    emu = start_emulator(instance, speed=5.0)
    try:
        got = asyncio.run(asyncio.wait_for(_ask(emu.api_port), 60.0))
    finally:
        assert emu.stop() == 0
    assert got["home"].latitude_deg == pytest.approx(PX4_SITL_HOME.lat_deg, abs=1e-7)
    assert got["home"].absolute_altitude_m == pytest.approx(PX4_SITL_HOME.alt_m, abs=0.01)


def test_mavsdk_takeoff_and_land_example_runs_unchanged(tmp_path, instance):
    """MAVSDK's takeoff_and_land example (waits for the global position, arms, takes off, lands) flies the emulator."""
    speed = 5.0
    truth = tmp_path / "truth.csv"
    emu = start_emulator(instance, "--truth-log", str(truth), "--truth-rate", "20", speed=speed)
    try:
        r = run_example_sped_up(emu, "mavsdk_takeoff_and_land.py")
    finally:
        assert emu.stop() == 0
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    assert "-- Global position estimate OK" in r.stdout and "-- Landing" in r.stdout
    with open(truth) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    assert max(float(row["z"]) for row in rows) > 0.9  # it climbed to MIS_TAKEOFF_ALT (1 m)
