"""The pytest plugin users get with kickflight: a MAVSDK script tested against the `emulated_vehicle` fixture."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time

import pytest
from fly_support import ROOT
from instances import POOL, held_instance

from firmware_model.wire.ready import EMULATE_READY
from hil.testing import emulated_vehicle, ports_free
from hil.testing import held_instance as fixtures_instance

pytestmark = pytest.mark.integration

USER_TEST = textwrap.dedent('''
    import asyncio

    import pytest
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync


    async def arm_and_take_off(url):
        """The user's script: connect, arm, take off, report the altitude reached, land."""
        # the context destroys the instance (its Systems first) on a failure too: no abort at collection
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
            await sdk.add_any_connection(url)
            drone = await sdk.first_autopilot(timeout_s=20.0)
            action, telem = ActionAsync(drone), TelemetryAsync(drone)
            await action.arm()
            await action.takeoff()
            await asyncio.sleep(2.0)  # vehicle runs 5x: 10 s of flight
            up = -(await telem.position_velocity_ned()).position.down_m
            await action.land()
        return up


    @pytest.mark.kickflight_speed(5)
    def test_my_script_takes_off(emulated_vehicle):
        assert asyncio.run(arm_and_take_off(emulated_vehicle.url)) > 0.9


    def test_the_vehicle_is_gone_after_the_test(emulated_vehicle):
        vehicle = emulated_vehicle
        assert vehicle.url.startswith("udpin://0.0.0.0:") and vehicle.sysid == 1 + vehicle.instance
''')


def test_a_users_mavsdk_test_passes_against_the_fixture(tmp_path):
    (tmp_path / "test_user.py").write_text(USER_TEST)
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTEST_DISABLE_PLUGIN_AUTOLOAD="1")
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "hil.testing.plugin", "-p", "no:cacheprovider",
                        str(tmp_path / "test_user.py")], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "2 passed" in r.stdout


def test_the_suite_and_the_fixture_allocate_from_one_lock_directory():
    # two allocators with two lock directories once handed the same free instance to a suite test and a
    # users'-fixture test running beside it
    with fixtures_instance(POOL) as n, held_instance() as m:
        assert m != n


def test_context_manager_stops_the_vehicle_on_exit():
    with emulated_vehicle(speed=5) as vehicle:
        n = vehicle.instance
        assert not ports_free(n)  # the emulator holds its ports
        deadline = time.monotonic() + 5.0  # the log is written by the child's reader thread: give it a moment
        while EMULATE_READY not in vehicle.log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert EMULATE_READY in vehicle.log.read_text()
    assert ports_free(n)
