"""MAVSDK 4 (native binding) flies goto, orbit and position-mode sticks on `hil emulate`, sets parameters as against
PX4, and sees the health and the parameters its examples wait for. One emulator, one flight for the module."""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import OrbitYawBehavior
from mavsdk.plugins.param import ParamError, ParamResult
from mavsdk.plugins.telemetry import FlightMode
from mavsdk_support import fly_on_emulator, until
from mavsdk_support import mode_is as _mode_is
from mavsdk_support import negate as _not

from firmware_model.px4.geo import PX4_SITL_HOME, reproject
from firmware_model.px4.manual_control import FENCE_MARGIN_M

pytestmark = pytest.mark.integration

SPEED = 4.0
FENCE_X_MAX = 1.0  # m: the default profile's fence, x and y in [-1, 1] (lab frame), up to 2 m
FLY_ALT = 1.2  # m above home (the lab floor)
GOTO_NE = (0.4, -0.3)  # m north, east of home
ORBIT_R = 0.5  # m
ORBIT_V = 0.5  # m/s


def _global(north: float, east: float) -> tuple[float, float]:
    return reproject(PX4_SITL_HOME, north, east)


async def _until(predicate, vehicle_s: float, what: str):
    return await until(predicate, vehicle_s / SPEED + 2.0, what)  # + 2 s wall: MAVSDK's own round trips


async def _ned(telem) -> tuple[float, float, float]:
    p = (await telem.position_velocity_ned()).position
    return p.north_m, p.east_m, p.down_m


async def _sample(telem, vehicle_s: float) -> list[tuple[float, float, float]]:
    out = []
    end = time.monotonic() + vehicle_s / SPEED
    while time.monotonic() < end:
        out.append(await _ned(telem))
        await asyncio.sleep(0.01)
    return out


async def _param_answers(param: ParamAsync) -> dict:
    out = {}
    for name, value in (("MPC_XY_CRUISE", 100.0), ("NO_SUCH_PARAM", 1.0)):
        try:
            await param.set_param_float(name, value)
            out[name] = "SUCCESS"
        except ParamError as exc:
            out[name] = exc.result
    return out


async def _goto(action, telem, north: float, east: float, out: dict, key: str) -> None:
    lat, lon = _global(north, east)
    await action.goto_location(lat, lon, PX4_SITL_HOME.alt_m + FLY_ALT, 0.0)
    target = (north, east, -FLY_ALT)
    await _until(lambda: _near(telem, target, 0.1), 15.0, f"goto {key} reached")
    await asyncio.sleep(2.0 / SPEED)  # arrived; then it holds there
    out[key] = [math.dist(p, target) for p in await _sample(telem, 2.0)]


async def _near(telem, target, tol: float) -> bool:
    return math.dist(await _ned(telem), target) < tol


async def _sticks(manual, telem, x: float, y: float, vehicle_s: float) -> list:
    samples = []
    end = time.monotonic() + vehicle_s / SPEED
    while time.monotonic() < end:
        await manual.set_manual_control_input(x, y, 0.5, 0.0)  # z 0.5: throttle centred
        samples.append(await _ned(telem))
        await asyncio.sleep(0.02)
    return samples


async def _collect(stream, into: list, convert) -> None:
    async for item in stream:
        into.append(convert(item))


async def _fly(port: int) -> dict:
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        assert drone is not None, "MAVSDK found no autopilot"
        action, telem = ActionAsync(drone), TelemetryAsync(drone)
        param, manual = ParamAsync(drone), ManualControlAsync(drone)
        out: dict = {"texts": [], "orbit_status": []}
        listeners = [asyncio.ensure_future(_collect(telem.subscribe_status_text(), out["texts"], lambda s: s.text)),
                     asyncio.ensure_future(_collect(MavlinkDirectAsync(drone).subscribe_message(
                         "ORBIT_EXECUTION_STATUS"), out["orbit_status"], lambda m: json.loads(m.fields_json)))]
        try:
            await _phases(out, action, telem, param, manual)
        finally:
            for task in listeners:
                task.cancel()
            await asyncio.gather(*listeners, return_exceptions=True)
    return out


async def _phases(out: dict, action, telem, param, manual) -> None:
    out["health_all_ok"] = await _until(telem.health_all_ok, 20.0, "all sensors healthy")
    out["health"] = await telem.health()
    out["rtl_alt"] = await action.get_return_to_launch_altitude()
    out["params"] = await _param_answers(param)
    await action.arm()
    await action.takeoff()
    await _until(lambda: _mode_is(telem, FlightMode.TAKEOFF), 5.0, "taking off")
    await _until(lambda: _mode_is(telem, FlightMode.HOLD), 20.0, "takeoff reached (Hold)")
    await _goto(action, telem, *GOTO_NE, out, "goto")
    out["goto_mode"] = await telem.flight_mode()
    before = await _ned(telem)
    lat, lon = _global(0.0, 5.0)  # 5 m east: outside the 2 m room
    await action.goto_location(lat, lon, PX4_SITL_HOME.alt_m + FLY_ALT, 0.0)  # PX4 acknowledges it
    out["outside_moved"] = max(math.dist(p, before) for p in await _sample(telem, 3.0))
    lat, lon = _global(0.0, 0.0)
    await action.do_orbit(ORBIT_R, ORBIT_V, OrbitYawBehavior.HOLD_INITIAL_HEADING, lat, lon,
                          PX4_SITL_HOME.alt_m + FLY_ALT)
    await _until(lambda: _mode_is(telem, FlightMode.POSCTL), 5.0, "orbit (PX4 shows POSCTL's main mode)")
    await asyncio.sleep(5.0 / SPEED)  # onto the circle and up to speed
    out["orbit"] = await _sample(telem, 2.2 * math.pi * ORBIT_R / ORBIT_V)  # a bit more than one turn
    await _goto(action, telem, 0.0, 0.0, out, "back")  # heading north (yaw 0) for the sticks
    await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
    await manual.start_position_control()
    out["posctl_mode"] = await _until(lambda: _mode_is(telem, FlightMode.POSCTL), 5.0, "position mode")
    out["stick_right"] = await _sticks(manual, telem, 0.0, 0.6, 5.0)  # roll right: east, up to the fence
    out["stick_centred"] = await _sticks(manual, telem, 0.0, 0.0, 2.0)
    await action.return_to_launch()  # as MAVSDK's do_orbit example ends: home, land, disarm
    out["rtl_mode"] = await _until(lambda: _mode_is(telem, FlightMode.RETURN_TO_LAUNCH), 5.0, "Return mode")
    await _until(lambda: _not(telem.armed), 30.0, "disarmed after Return")
    out["after_rtl"] = await _ned(telem)


@pytest.fixture(scope="module")
def flight(module_instance):
    return fly_on_emulator(module_instance, _fly, 90.0, speed=SPEED)


def test_mavsdk_health_all_ok_and_action_parameters_readable(flight):
    h = flight["health"]
    assert flight["health_all_ok"] is True  # what MAVSDK's mission example waits for
    assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok
    assert flight["rtl_alt"] == pytest.approx(1.0)  # RTL_RETURN_ALT: takeoff_and_land (MAVSDK 4) reads it first


def test_mavsdk_set_param_out_of_range_and_unknown_get_the_errors_px4_gives(flight):
    assert flight["params"] == {"MPC_XY_CRUISE": ParamResult.VALUE_OUT_OF_RANGE,
                                "NO_SUCH_PARAM": ParamResult.DOES_NOT_EXIST}


def test_mavsdk_goto_location_reaches_the_target_and_holds(flight):
    assert flight["goto_mode"] == FlightMode.HOLD  # AUTO.LOITER, as PX4
    assert max(flight["goto"]) < 0.05, f"hold error up to {max(flight['goto']):.3f} m"


def test_mavsdk_goto_outside_the_fence_is_ignored_with_px4s_statustext(flight):
    assert "Reposition is outside geofence" in flight["texts"]
    assert flight["outside_moved"] < 0.05


def test_mavsdk_do_orbit_flies_the_asked_radius(flight):
    radii = [math.hypot(n, e) for n, e, _ in flight["orbit"]]
    angles = [math.atan2(e, n) for n, e, _ in flight["orbit"]]
    swept = sum(abs(math.remainder(b - a, 2 * math.pi)) for a, b in zip(angles, angles[1:], strict=False))
    assert swept > 1.8 * math.pi  # it went round
    assert max(abs(r - ORBIT_R) for r in radii) < 0.05, f"radius {min(radii):.3f}..{max(radii):.3f} m"
    status = flight["orbit_status"]
    assert status, "no ORBIT_EXECUTION_STATUS"
    lat, lon = _global(0.0, 0.0)
    assert status[-1]["radius"] == pytest.approx(ORBIT_R)  # positive: clockwise, PX4's sign
    assert (status[-1]["x"], status[-1]["y"]) == (round(lat * 1e7), round(lon * 1e7))
    assert status[-1]["z"] == pytest.approx(PX4_SITL_HOME.alt_m + FLY_ALT, abs=0.01)


def test_mavsdk_position_mode_sticks_move_the_vehicle_and_stop_at_the_fence(flight):
    assert flight["posctl_mode"] is True
    right = flight["stick_right"]
    east = [e for _, e, _ in right]
    assert max(east) < FENCE_X_MAX  # never outside the fence
    assert east[-1] == pytest.approx(FENCE_X_MAX - FENCE_MARGIN_M, abs=0.05)  # stopped at the fence's margin
    assert max(abs(n) for n, _, _ in right) < 0.1  # roll moves sideways only (heading north)
    still = flight["stick_centred"]
    assert max(math.dist(p, still[0]) for p in still) < 0.05  # sticks centred: holds


def test_mavsdk_return_to_launch_flies_home_lands_and_disarms(flight):
    assert flight["rtl_mode"] is True  # AUTO.RTL, which MAVSDK shows as RETURN_TO_LAUNCH
    n, e, d = flight["after_rtl"]
    assert math.hypot(n, e) < 0.1 and d == pytest.approx(0.0, abs=0.03)  # on the floor at home (0, 0)
