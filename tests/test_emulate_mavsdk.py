"""MAVSDK (an independent MAVLink stack, the native mavsdk 4 binding) flies the emulated vehicle as it flies PX4 SITL."""

from __future__ import annotations

import asyncio
import csv
import math
import os
import time

import pytest
from emulate_harness import ROOT, connect, run_example_sped_up, start_emulator, wait_for
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import FlightMode
from mavsdk_support import fly_on_emulator
from mavsdk_support import mode_is as _mode_is
from mavsdk_support import negate as _not
from mavsdk_support import until as _until
from pymavlink import mavutil

pytestmark = pytest.mark.integration

SPEED = 4.0


async def _fly(port: int) -> dict:
    # the context destroys the instance (its Systems first) on a failure too: no abort at collection
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        assert drone is not None, "MAVSDK found no autopilot"
        action, offboard, telem = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        out: dict = {"connected_mode": await telem.flight_mode()}
        # what mocap-lab scripts wait for: MAVSDK reads it from SYS_STATUS (vision position, pre-arm bits)
        health = await _until(lambda: _healthy(telem), 5.0, "local position and armable health")
        out["global_ok"] = health.is_global_position_ok
        await action.arm()
        await _until(telem.armed, 5.0, "armed")
        await action.takeoff()
        await _until(lambda: _below(telem, -0.9), 10.0, "climbing to the takeoff altitude")
        await _until(lambda: _mode_is(telem, FlightMode.HOLD), 10.0, "takeoff reached (Hold)")
        await asyncio.sleep(1.0 / SPEED)
        pv = await telem.position_velocity_ned()
        out["after_takeoff_down"] = pv.position.down_m
        target = (0.3, 0.5, -1.2)  # NED: 0.3 m north, 0.5 m east, 1.2 m up
        await offboard.set_position_ned(PositionNedYaw(*target, 0.0))  # MAVSDK streams it from now on, at 20 Hz
        # PX4 enters OFFBOARD only on a setpoint younger than COM_OF_LOSS_T (1 s of vehicle time: 0.25 s here):
        # let the stream run two of its periods first, as PX4's offboard guide asks of any client
        await asyncio.sleep(0.1)
        await offboard.start()
        out["offboard_mode"] = await _until(lambda: _mode_is(telem, FlightMode.OFFBOARD), 3.0, "offboard mode")
        await asyncio.sleep(6.0 / SPEED)  # 6 s of vehicle time to get there
        errors = []
        end = time.monotonic() + 2.0 / SPEED  # then 2 s of vehicle time holding
        while time.monotonic() < end:
            p = (await telem.position_velocity_ned()).position
            errors.append(math.dist((p.north_m, p.east_m, p.down_m), target))
            await asyncio.sleep(0.01)
        out["hold_errors"] = errors
        await action.land()
        await _until(lambda: _not(telem.armed), 15.0, "disarmed after landing")
        out["final_down"] = (await telem.position_velocity_ned()).position.down_m
    return out


async def _healthy(telem):
    h = await telem.health()
    return h if h.is_local_position_ok and h.is_armable and h.is_home_position_ok else None


async def _below(telem, down: float) -> bool:
    return (await telem.position_velocity_ned()).position.down_m < down


def test_mavsdk_arms_takes_off_flies_offboard_holds_lands_and_disarms(instance):
    out = fly_on_emulator(instance, _fly, 60.0, speed=SPEED)
    assert out["connected_mode"] == FlightMode.HOLD  # what PX4 SITL shows before a flight
    assert out["global_ok"] is True  # the global position of the lab geo-origin, as PX4 SITL's simulated GPS
    assert out["after_takeoff_down"] == pytest.approx(-1.0, abs=0.06)  # MIS_TAKEOFF_ALT = 1 m
    assert len(out["hold_errors"]) > 10
    assert max(out["hold_errors"]) < 0.05, f"hold error up to {max(out['hold_errors']):.3f} m"
    assert out["final_down"] == pytest.approx(0.0, abs=0.02)  # on the floor


def test_mavsdk_offboard_example_flies_unchanged(tmp_path, instance):
    """MAVSDK's offboard_position_ned example, changed only in its connection URL, flies the emulator.

    The script runs as written; its asyncio.sleep waits are divided by the
    emulator's --speed (a wrapper, not an edit), so its 45 s of flight take 11 s.
    It starts offboard right after its first setpoint. On a busy machine the
    emulator read that setpoint, the switch and the stream's next setpoint in
    one cycle and coalesced the first into the third, so the switch was refused
    ("no offboard setpoint stream"; CI of b22c04f); the emulator now coalesces
    only runs of streamed messages (tests/test_vehicle_input_budget.py). The
    vehicle is set as a lab sets a SITL run faster than real time: COM_OF_LOSS_T
    times the speed, 1 s of host time as on a vehicle in real time.
    """
    speed = 4.0
    truth = tmp_path / "truth.csv"
    # the example flies 10 m: the emulator's fence (the default profile's 2 m room otherwise) must be a field's
    emu = start_emulator(instance, "--truth-log", str(truth), "--truth-rate", "20", "--profile",
                         os.path.join(ROOT, "examples", "mavsdk_field.toml"), speed=speed)
    try:
        conn = connect(emu)  # closed before the example binds the same port
        conn.mav.param_set_send(emu.sysid, 1, b"COM_OF_LOSS_T", speed * 1.0,
                                mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        kept = wait_for(conn, lambda m: m.param_id == "COM_OF_LOSS_T", "PARAM_VALUE", 3.0)
        conn.close()
        assert kept is not None and kept.param_value == pytest.approx(speed * 1.0)
        r = run_example_sped_up(emu, "mavsdk_offboard_position_ned.py")
    finally:
        assert emu.stop() == 0
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    assert "failed" not in r.stdout
    with open(truth) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    pts = [(float(r["x"]), float(r["y"]), float(r["z"])) for r in rows]
    # NED (5 N, 10 E, -5 D) is lab (x 10, y 5, z 5): the third leg's corner was reached
    assert min(math.dist(p, (10.0, 5.0, 5.0)) for p in pts) < 0.1
    # and the last leg, (0 N, 10 E, 0 D), brought it down to the floor at x = 10
    assert pts[-1][2] == pytest.approx(0.0, abs=0.01) and pts[-1][0] == pytest.approx(10.0, abs=0.2)


async def _arm_then_disarm(port: int) -> tuple[bool, bool]:
    # the context destroys the instance (its Systems first) on a failure too: no abort at collection
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        drone = await sdk.first_autopilot(timeout_s=20.0)
        action, telem = ActionAsync(drone), TelemetryAsync(drone)
        await _until(lambda: _healthy(telem), 5.0, "armable")
        await action.arm()
        armed = await _until(telem.armed, 5.0, "armed")
        await action.disarm()  # COMMAND_LONG with NaN in its unused params: MAVSDK waits for the ACK
        await _until(lambda: _not(telem.armed), 5.0, "disarmed")
    return armed, True


def test_mavsdk_disarm_with_nan_params_is_acknowledged(instance):
    # issue 14: a NaN parameter raised in the handler, no ACK came, action.disarm() never returned
    emu = start_emulator(instance, speed=SPEED)
    try:
        armed, disarmed = asyncio.run(asyncio.wait_for(_arm_then_disarm(emu.api_port), 40.0))
    finally:
        assert emu.stop() == 0
    assert armed and disarmed
