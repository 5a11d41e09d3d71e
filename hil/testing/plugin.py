"""pytest plugin shipped with kickflight (entry point ``pytest11``): an emulated vehicle per test.

    def test_my_mission(emulated_vehicle):
        run_my_mavsdk_script(emulated_vehicle.url)   # "udpin://0.0.0.0:14540+N"

The fixture starts `hil emulate` on a free instance (see ``hil.testing``),
yields an ``EmulatedVehicle`` (``url`` for MAVSDK, ``mavlink_url`` for
pymavlink, ``instance``, ``sysid``), and stops it after the test. Its
speed is 1 (real time) unless the test is marked
``@pytest.mark.kickflight_speed(5)``.
"""

from __future__ import annotations

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker the fixture reads."""
    config.addinivalue_line("markers", "kickflight_speed(s): run the emulated_vehicle fixture's vehicle s times faster")


@pytest.fixture
def emulated_vehicle(request: pytest.FixtureRequest):
    """An emulated PX4-like vehicle (MAVLink, PX4 SITL's ports) for this test; stopped afterwards."""
    # lazy: pytest loads this plugin in every session of every suite; the emulator machinery only when used
    from hil.testing import emulated_vehicle as start

    marker = request.node.get_closest_marker("kickflight_speed")
    speed = float(marker.args[0]) if marker else 1.0
    with start(speed=speed) as vehicle:
        yield vehicle
