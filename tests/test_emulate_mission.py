"""MAVSDK 4's mission and geofence plugins against `hil emulate`: upload, fly, download, clear, and refusals."""

from __future__ import annotations

import asyncio
import contextlib
import csv
import math
import time

import pytest
from emulate_harness import start_emulator
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.geofence import FenceType, GeofenceData, GeofenceError, Point, Polygon
from mavsdk.plugins.mission import MissionError, MissionItem, MissionPlan, MissionResult

from firmware_model.px4.geo import PX4_SITL_HOME, reproject

pytestmark = pytest.mark.integration

SPEED = 4.0
RADIUS = 0.1  # m, each waypoint's acceptance radius
# lab (x east, y north, height above home) of the waypoints: inside the default profile's 2 m room
CORNERS = [(0.0, 0.0, 1.0), (0.6, 0.0, 1.0), (0.6, 0.6, 1.3), (0.0, 0.6, 1.0)]


@pytest.fixture(scope="module")
def emu(module_instance, tmp_path_factory):
    truth = tmp_path_factory.mktemp("mission") / "truth.csv"
    e = start_emulator(module_instance, "--truth-log", str(truth), "--truth-rate", "50", speed=SPEED)
    e.truth = truth
    yield e
    assert e.stop() == 0


@pytest.fixture
def flown(instance, tmp_path):
    """An emulator of the test's own: the test stops it to read its whole truth log."""
    truth = tmp_path / "truth.csv"
    e = start_emulator(instance, "--truth-log", str(truth), "--truth-rate", "50", speed=SPEED)
    e.truth = truth
    yield e
    e.stop()


def _item(x: float, y: float, z: float) -> MissionItem:
    lat, lon = reproject(PX4_SITL_HOME, y, x)
    return MissionItem(lat, lon, z, float("nan"), True, float("nan"), float("nan"), MissionItem.CameraAction.NONE,
                       float("nan"), float("nan"), RADIUS, float("nan"), float("nan"), MissionItem.VehicleAction.NONE)


def _point(x: float, y: float) -> Point:
    lat, lon = reproject(PX4_SITL_HOME, y, x)
    return Point(lat, lon)


async def _until(predicate, timeout_wall: float, what: str):
    deadline = time.monotonic() + timeout_wall
    while time.monotonic() < deadline:
        value = await predicate()
        if value:
            return value
        await asyncio.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.asynccontextmanager
async def _drone(port: int):
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        assert drone is not None, "MAVSDK found no autopilot"
        yield drone


async def _fly_mission(port: int) -> dict:
    out: dict = {"progress": []}
    async with _drone(port) as drone:
        mission, telem, action = MissionAsync(drone), TelemetryAsync(drone), ActionAsync(drone)
        await ParamAsync(drone).set_param_float("NAV_MC_ALT_RAD", 0.1)  # a room's heights, not PX4's 0.8 m
        await mission.set_return_to_launch_after_mission(True)
        plan = MissionPlan([_item(*c) for c in CORNERS])
        await mission.upload_mission(plan)
        out["downloaded"] = (await mission.download_mission()).mission_items
        out["rtl_after"] = await mission.get_return_to_launch_after_mission()

        async def progress():
            async for p in mission.subscribe_mission_progress():
                out["progress"].append((p.current, p.total))

        watcher = asyncio.ensure_future(progress())
        try:
            await _until(lambda: _healthy(telem), 10.0, "armable")
            await action.arm()
            await mission.start_mission()  # DO_SET_MODE AUTO.MISSION, on the ground: the vehicle climbs first
            await _until(mission.is_mission_finished, 60.0, "mission finished")
            await _until(lambda: _not(telem.armed), 30.0, "landed at home and disarmed (RTL after the mission)")
        finally:
            watcher.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await watcher
        await mission.clear_mission()
        out["after_clear"] = (await mission.download_mission()).mission_items
    return out


async def _healthy(telem):
    h = await telem.health()
    return h.is_local_position_ok and h.is_armable and h.is_home_position_ok


async def _not(fn) -> bool:
    return not await fn()


def _truth(emu) -> list[tuple[float, float, float]]:
    """Return the vehicle's true path, read after the emulator stopped: running, it flushes its truth log once a
    second of wall time, and on a busy machine the file's last row was still the descent (0.43 m up)."""
    assert emu.stop() == 0
    with open(emu.truth) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    return [(float(r["x"]), float(r["y"]), float(r["z"])) for r in rows]


def test_mavsdk_uploads_flies_downloads_and_clears_a_mission_inside_the_room(flown):
    emu = flown
    out = asyncio.run(asyncio.wait_for(_fly_mission(emu.api_port), 120.0))
    down = out["downloaded"]
    assert len(down) == len(CORNERS) and out["rtl_after"] is True  # MAVSDK reads its RTL item back
    for item, (x, y, z) in zip(down, CORNERS, strict=True):
        lat, lon = reproject(PX4_SITL_HOME, y, x)
        assert item.latitude_deg == pytest.approx(lat, abs=1e-7) and item.longitude_deg == pytest.approx(lon, abs=1e-7)
        assert item.relative_altitude_m == pytest.approx(z) and item.acceptance_radius_m == pytest.approx(RADIUS)
    assert out["after_clear"] == []
    currents = [c for c, _ in out["progress"]]
    assert currents == sorted(currents) and currents[-1] == len(CORNERS)  # 0, 1, 2, 3, then finished
    assert all(total == len(CORNERS) for _, total in out["progress"])
    path = _truth(emu)
    for x, y, z in CORNERS:  # the vehicle passed each waypoint within its acceptance radius
        near = [math.hypot(p[0] - x, p[1] - y) for p in path if abs(p[2] - z) < 0.1]
        assert near and min(near) < RADIUS, (x, y, z)
    assert all(p[2] < 2.0 and abs(p[0]) < 1.0 and abs(p[1]) < 1.0 for p in path)  # never outside the fence
    assert math.hypot(*path[-1][:2]) < 0.05 and path[-1][2] < 0.01  # back on the floor at home


async def _refusals(port: int) -> dict:
    out: dict = {}
    async with _drone(port) as drone:
        mission, geofence = MissionAsync(drone), GeofenceAsync(drone)
        texts: list[str] = []

        async def listen():
            async for st in TelemetryAsync(drone).subscribe_status_text():
                texts.append(st.text)

        listener = asyncio.ensure_future(listen())
        await asyncio.sleep(0.3)
        try:
            with pytest.raises(MissionError) as refused:
                await mission.upload_mission(MissionPlan([_item(0.0, 0.0, 1.0), _item(3.0, 0.0, 1.0)]))
            out["mission_result"] = refused.value.result
            square = [_point(x, y) for x, y in ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))]
            await geofence.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], []))
            out["fence_back"] = await geofence.download_geofence()
            wide = [_point(x, y) for x, y in ((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0))]
            with pytest.raises(GeofenceError):
                await geofence.upload_geofence(GeofenceData([Polygon(wide, FenceType.INCLUSION)], []))
            # the small fence is in force: a waypoint inside the room but outside it is refused
            with pytest.raises(MissionError):
                await mission.upload_mission(MissionPlan([_item(0.8, 0.0, 1.0)]))
            await geofence.clear_geofence()
            await mission.upload_mission(MissionPlan([_item(0.8, 0.0, 1.0)]))  # the room alone again
            await asyncio.sleep(0.3)
        finally:
            listener.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await listener
        out["texts"] = texts
    return out


def test_mavsdk_mission_outside_the_fence_and_a_widening_geofence_are_refused(emu):
    out = asyncio.run(asyncio.wait_for(_refusals(emu.api_port), 90.0))
    assert out["mission_result"] == MissionResult.PROTOCOL_ERROR  # MAV_MISSION_ERROR, as MAVSDK names it
    joined = " ".join(out["texts"])
    assert "Mission refused: item 1 is outside the geofence" in joined
    assert "would widen the lab's fence" in joined
    polygons = out["fence_back"].polygons
    assert len(polygons) == 1 and len(polygons[0].points) == 4
