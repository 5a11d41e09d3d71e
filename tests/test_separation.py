"""The separation guard between vehicles of one session (safety.separation, hil.fly.multi's runtime hold)."""

from __future__ import annotations

import io

import numpy as np
import pytest

from hil.fly.multi import Fleet
from safety.separation import admits, closest, first_breach, held_point, nearest, on_grid

pytestmark = pytest.mark.unit


def _line(y: float, n: int = 31, fps: float = 30.0, x1: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) / fps
    pos = np.stack([np.linspace(0.0, x1, n), np.full(n, y), np.full(n, 1.0)], axis=1)
    return t, pos


def test_two_legs_30_cm_apart_come_no_closer_than_30_cm():
    a = closest(["left", "right"], [_line(0.15), _line(-0.15)], "reference")
    assert a is not None and a.distance_m == pytest.approx(0.30)
    assert first_breach(["left", "right"], [_line(0.15), _line(-0.15)], 0.2, "reference") is None


def test_crossing_paths_are_refused_at_the_first_instant_too_close_naming_the_pair():
    t = np.arange(31) / 30.0
    across = np.stack([np.full(31, 0.25), np.linspace(-0.5, 0.5, 31), np.ones(31)], axis=1)  # crosses x = 0.25
    b = first_breach(["a", "b"], [_line(0.0), (t, across)], 0.2, "predicted")
    assert b is not None and (b.a, b.b, b.what) == ("a", "b", "predicted")
    assert b.distance_m < 0.2 and 0.0 < b.t < 1.0
    assert b.refusal(0.2).startswith("vehicles a and b: predicted positions ")
    assert "below [separation] min_m = 0.2 m" in b.refusal(0.2)


def test_a_path_that_ended_holds_its_last_point_on_the_common_clock():
    short_t, short = _line(0.0, n=11, x1=0.5)  # ends at x = 0.5 after 1/3 s
    grid = np.array([0.0, 1.0, 2.0])
    held = on_grid(short_t, short, grid)
    assert held[1:, 0].tolist() == [0.5, 0.5]
    # a long vehicle that later flies through where the short one hovers is caught
    t = np.arange(61) / 30.0
    later = np.stack([np.full(61, 0.5), np.linspace(1.0, -1.0, 61), np.ones(61)], axis=1)
    assert first_breach(["short", "long"], [(short_t, short), (t, later)], 0.2, "reference") is not None


def test_a_setpoint_is_admitted_only_min_m_from_every_known_position():
    assert nearest((0, 0, 1), [None, (0.3, 0, 1)]) == pytest.approx(0.3)
    assert admits((0, 0, 1), [None, (0.3, 0, 1)], 0.2)
    assert not admits((0, 0, 1), [(0.1, 0, 1)], 0.2)
    assert held_point((0, 0, 1), (0, -0.5, 1), [(0.1, 0, 1)], 0.2) == (0, -0.5, 1)  # the last safe point
    assert held_point((0, 0, 1), None, [(0.1, 0, 1)], 0.2) == (0, 0, 1)
    assert held_point((0, 0, 1), (0, -0.5, 1), [(0.5, 0, 1)], 0.2) is None


def test_the_later_vehicle_keeps_its_last_safe_setpoint_and_the_session_says_so_once_per_episode():
    log = io.StringIO()
    fleet = Fleet(["a", "b"], 0.2, stream=log)
    a, b = fleet.members["a"], fleet.members["b"]
    a.position(lambda: (0.0, 0.0, 1.0))
    b.position(lambda: (0.0, 0.5, 1.0))
    a.sent((0.0, 0.0, 1.0))
    first = (0.0, 0.5, 1.0)
    assert b.separate(first) is first
    b.sent(first)
    for y in (0.15, 0.1, 0.05):  # b's reference walks into a: held at its last safe point each time
        assert b.separate((0.0, y, 1.0)) == first
    assert b.separate((0.0, 0.4, 1.0)) == (0.0, 0.4, 1.0)  # the way is clear again
    assert b.separate((0.0, 0.1, 1.0)) == (0.0, 0.4, 1.0)  # a second episode
    lines = log.getvalue().splitlines()
    assert sum("holds its last safe setpoint" in ln for ln in lines) == 2
    assert sum("released" in ln for ln in lines) == 1
    assert (b.hold.episodes, b.hold.setpoints) == (2, 4)
    assert a.hold.episodes == 0
    assert fleet.closest is not None and fleet.closest[0] == pytest.approx(0.5)


def test_one_vehicle_stopping_lands_every_other_and_only_the_others():
    fleet = Fleet(["a", "b", "c"], 0.2, stream=io.StringIO())
    assert fleet.members["a"].stop_reason() is None
    fleet.members["b"].left("failsafe (fence) at vehicle time 3.00 s")
    fleet.members["c"].left("interrupted")  # the first stop names the session's
    assert fleet.members["b"].stop_reason() is None
    why = fleet.members["a"].stop_reason()
    assert why == "vehicle b stopped (failsafe (fence) at vehicle time 3.00 s): every vehicle lands"
    assert fleet.stopped == ("b", "failsafe (fence) at vehicle time 3.00 s")


def test_no_replay_starts_before_every_vehicle_settled_and_all_start_at_one_instant():
    fleet = Fleet(["a", "b"], 0.2, stream=io.StringIO())
    fleet.members["a"].settled()
    assert fleet.members["a"].start_wall() is None
    fleet.members["b"].settled()
    t = fleet.members["a"].start_wall()
    assert t is not None and fleet.members["b"].start_wall() == t


def test_a_vehicle_that_never_settles_stops_the_session():
    fleet = Fleet(["a", "b"], 0.2, stream=io.StringIO(), settle_wait_s=0.0)
    fleet.members["a"].settled()
    assert fleet.members["a"].start_wall() is None
    assert fleet.members["a"].stop_reason() == ("vehicle b stopped (not settled 0 s after the first vehicle): "
                                                "every vehicle lands")
