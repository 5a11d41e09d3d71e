"""Decks a profile declares (``[vehicle] decks``): their flags and their measurements from the true state."""

from __future__ import annotations

import math
import statistics

import pytest

from firmware_model.crazyflie.decks import FLOW_PERIOD_S, NPIX, THETAPIX, DeckSensors, validate_decks
from firmware_model.crazyflie.params import crazyflie2
from hil.cli import main
from safety.profile import load_profile
from trajectories.errors import InputError

LEVEL = (1.0, 0.0, 0.0, 0.0)

pytestmark = pytest.mark.unit


def _hover(d: DeckSensors, seconds: float, pos, vel=(0.0, 0.0, 0.0), quat=LEVEL, omega=(0.0, 0.0, 0.0)):
    ranges, dx, dy = [], [], []
    t = 0.0
    while t < seconds:
        d.step(t, pos, vel, quat, omega, 0.0)
        ranges.append(d.zrange)
        dx.append(d.delta_x)
        dy.append(d.delta_y)
        t += 0.005  # the commander tick
    return ranges, dx[1::2], dy[1::2]


def test_flow2_sets_its_flags_and_ranges_the_floor_with_the_firmware_noise():
    d = DeckSensors(("flow2",), seed=1)
    assert d.flag("bcFlow2") == 1.0 and d.flag("bcZRanger2") == 1.0 and d.flag("bcLighthouse4") == 0.0
    ranges, _, _ = _hover(d, 10.0, (0.0, 0.0, 0.5))
    assert abs(statistics.mean(ranges) - 500.0) < 0.5
    assert 1.0 < statistics.stdev(ranges) < 4.0  # zranger2.c: 2.5 mm std at 2.5 m and below
    ranges, _, _ = _hover(DeckSensors(("zranger2",), seed=1), 10.0, (0.0, 0.0, 3.5))
    assert abs(statistics.mean(ranges) - 3500.0) < 10.0 and statistics.stdev(ranges) > 30.0  # 55 mm at 3.5 m
    ranges, _, _ = _hover(DeckSensors(("zranger2",)), 1.0, (0.0, 0.0, 4.5))
    assert set(ranges) == {8190}  # beyond the sensor: the driver's outliers


def test_ranger_measures_along_the_tilted_body_axis():
    tilt = math.radians(20.0)
    q = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)  # 20 degrees of roll
    ranges, _, _ = _hover(DeckSensors(("zranger2",), seed=2), 10.0, (0.0, 0.0, 1.0), quat=q)
    assert abs(statistics.mean(ranges) - 1000.0 / math.cos(tilt)) < 1.0


def test_flow_counts_are_the_firmware_model_of_velocity_over_height():
    d = DeckSensors(("flow2",), seed=3)
    _, dx, dy = _hover(d, 20.0, (0.0, 0.0, 0.5), vel=(0.5, 0.0, 0.0))
    # mm_flow.c: predictedNX = dt Npix / thetapix (vx / z), in counts of FLOW_RESOLUTION 0.1; accpx = -deltaY
    expect = FLOW_PERIOD_S * NPIX / THETAPIX * (0.5 / 0.5) / 0.1
    assert abs(-statistics.mean(dy) - expect) < 0.05 and abs(statistics.mean(dx)) < 0.05
    assert all(v == int(v) for v in dy)  # whole counts, the fraction carried
    _, dx, _ = _hover(DeckSensors(("flow2",), seed=3), 20.0, (0.0, 0.0, 0.5), omega=(0.2, 0.0, 0.0))
    assert abs(-statistics.mean(dx) - FLOW_PERIOD_S * NPIX / THETAPIX * 0.2 / 0.1) < 0.05  # + omega_x on y


def test_no_deck_measures_nothing():
    ranges, dx, dy = _hover(DeckSensors(()), 1.0, (0.0, 0.0, 0.5), vel=(0.5, 0.0, 0.0))
    assert set(ranges) == {0.0} and set(dx) == {0.0} and set(dy) == {0.0}


def test_profile_declares_decks_and_refuses_unknown_ones(tmp_path, capsys):
    p = tmp_path / "lab.toml"
    p.write_text('[vehicle]\ndecks = ["flow2"]\nmass = 0.032\n')
    prof = load_profile(str(p))
    assert prof.vehicle["decks"] == ["flow2"]
    assert crazyflie2().with_overrides(prof.vehicle).mass == 0.032  # decks are not a body parameter
    for bad, why in (('"flow2"', r"\[vehicle\] decks: must be a list of deck names"),
                     ("[1]", r"\[vehicle\] decks: must be a list of deck names"),
                     ('["flow3"]', r"\[vehicle\]\.decks: unknown deck 'flow3'"),
                     ('["flow2", "flow2"]', r"\[vehicle\]\.decks: a deck is listed twice")):
        p.write_text(f"[vehicle]\ndecks = {bad}\n")
        with pytest.raises(InputError, match=f"lab.toml: {why}"):
            crazyflie2().with_overrides(load_profile(str(p)).vehicle, where=f"{p}: [vehicle]")
    p.write_text('[vehicle]\ndecks = ["lighthouse"]\n')
    assert main(["check", "S2-T4", "--profile", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "unknown deck 'lighthouse'" in err


def test_validate_decks_names_the_known_ones():
    with pytest.raises(InputError, match="known: flow2, zranger2"):
        validate_decks(["x"], "where")
