"""AUTO.RTL (MAVSDK's action.return_to_launch, MAV_CMD_NAV_RETURN_TO_LAUNCH): climb, fly home, land, disarm.

Flown against the vehicle core in lockstep (tests/core_flight.py): no process, no socket. Before, the
command was UNSUPPORTED and MAVSDK's do_orbit example ended on COMMAND_DENIED.
"""

from __future__ import annotations

import math

import pytest
from core_flight import CoreFlight

from firmware_model.px4.commander import MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED
from firmware_model.px4.geofence import FenceBox
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.sim

LAB = FenceBox((-1.5, -1.5, 0.2), (1.5, 1.5, 2.0))


def _away(flight: CoreFlight, pos=(1.0, 0.6, 0.8)) -> None:
    flight.take_off()
    flight.offboard(pos)
    for _ in range(80):  # 4 s at the replay's 20 Hz
        flight.setpoint(pos)
        flight.run(0.05)
    assert math.dist(flight.position(), pos) < 0.05


def _return(flight: CoreFlight, seconds: float = 20.0) -> list[tuple[float, float, float, Px4Mode, bool]]:
    cmd = flight.core.commander
    assert cmd.set_mode(Px4Mode.RTL, flight.t) == MAV_RESULT_ACCEPTED
    track = []
    while cmd.armed and seconds > 0:
        flight.run(0.05)
        seconds -= 0.05
        track.append((*flight.position(), cmd.mode, cmd.armed))
    return track


def test_return_climbs_to_rtl_return_alt_flies_home_lands_and_disarms_in_rtl():
    flight = CoreFlight(fence=LAB)
    flight.set_param("RTL_RETURN_ALT", 1.5)
    _away(flight)
    home = flight.core.home
    track = _return(flight)
    cmd = flight.core.commander
    assert not cmd.armed, "still armed 20 s after Return"
    assert {mode for *_, mode, _ in track} == {Px4Mode.RTL}  # one mode from the command to the disarm, as PX4
    top = max(z for _, _, z, *_ in track)
    assert top == pytest.approx(home[2] + 1.5, abs=0.05)
    # the climb comes first: the vehicle is still where it was until it is up there
    first_high = next(i for i, (_, _, z, *_) in enumerate(track) if z > home[2] + 1.45)
    assert math.hypot(track[first_high][0] - 1.0, track[first_high][1] - 0.6) < 0.1
    x, y, z = flight.position()
    assert math.hypot(x - home[0], y - home[1]) < 0.1 and z == pytest.approx(home[2], abs=0.03)
    assert all(LAB.lo[2] - 0.2 <= z <= LAB.hi[2] and abs(x) <= LAB.hi[0] for x, _, z, *_ in track)


def test_return_stays_below_the_fence_ceiling():
    flight = CoreFlight(fence=FenceBox((-1.5, -1.5, 0.2), (1.5, 1.5, 1.2)))
    flight.set_param("RTL_RETURN_ALT", 5.0)  # asks for 5 m in a 1.2 m room
    _away(flight)
    track = _return(flight)
    assert not flight.core.commander.armed
    assert max(z for _, _, z, *_ in track) < 1.2 - 0.1  # the sticks' margin below the ceiling, not 5 m


def test_return_on_the_ground_is_refused_and_said():
    flight = CoreFlight(fence=LAB)
    cmd = flight.core.commander
    assert cmd.arm(flight.t) == MAV_RESULT_ACCEPTED
    assert cmd.set_mode(Px4Mode.RTL, flight.t) == MAV_RESULT_TEMPORARILY_REJECTED
    assert cmd.mode is not Px4Mode.RTL
    assert (4, "Return denied: already landed") in cmd.messages
