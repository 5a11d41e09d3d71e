"""firmware_model/crazyflie against the real crazyflie-firmware: golden vectors from tools/firmware_golden.py.

The vectors (tests/data/firmware_golden_<tag>.npz, one per supported release, commit in
its _meta.json) were produced by compiling that release's own controller, mixer and
motor-chain sources; no compiler is needed here. Every test runs for every release
(firmware_model/crazyflie/release.py), the model set to that release. Targets (issue 13):
controllers within 1e-4 relative (of the output's scale: the channel's largest magnitude
in the set, so a value crossing zero is not divided by ~0), motor PWM within 1 count.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.commander import SP_SIZE
from firmware_model.crazyflie.controllers import get_controller
from firmware_model.crazyflie.mixer import CTL_SIZE, cap, compensate, distribute
from firmware_model.crazyflie.params import PWM_BITS, VARIANTS
from firmware_model.crazyflie.release import RELEASES

pytestmark = pytest.mark.unit

DATA = Path(__file__).parent / "data"
GOLD = {tag: np.load(DATA / f"firmware_golden_{tag}.npz") for tag in RELEASES}
META = {tag: json.loads((DATA / f"firmware_golden_{tag}_meta.json").read_text()) for tag in RELEASES}
CASES = [(tag, c) for tag, r in RELEASES.items() for c in r.controllers]
REL = 1e-4


def _run(tag: str, name: str, rows: np.ndarray, fresh: bool) -> np.ndarray:
    spec = get_controller(name)
    g = spec.gain_array(RELEASES[tag])
    s = np.zeros(spec.state_size)
    ctl = np.zeros(CTL_SIZE)
    out = np.zeros((rows.shape[0], CTL_SIZE))
    for i, r in enumerate(rows.astype(np.float64)):
        sp, est = np.ascontiguousarray(r[:SP_SIZE]), np.ascontiguousarray(r[SP_SIZE:])
        if fresh or i == 0:
            spec.reset(g, s, est)
            ctl[:] = 0.0
        spec.control(0 if fresh else i, sp, est, g, s, ctl)
        out[i] = ctl
    return out


def _assert_close(got: np.ndarray, want: np.ndarray, what: str) -> None:
    scale = np.maximum(np.abs(want).max(axis=0), 1e-12)
    err = np.abs(got - want) / scale
    worst = np.unravel_index(np.argmax(err), err.shape)
    assert err.max() <= REL, f"{what}: row {worst[0]} channel {worst[1]}: {got[worst]} vs firmware {want[worst]}"


@pytest.mark.parametrize("tag", RELEASES)
def test_vectors_name_the_release_and_its_commit(tag):
    meta = META[tag]
    assert meta["tag"] == tag
    assert len(meta["commit"]) == 40 and all(c in "0123456789abcdef" for c in meta["commit"])
    assert set(meta["controllers"]) == set(RELEASES[tag].controllers)


@pytest.mark.parametrize("tag,name", CASES)
def test_controller_fresh_matches_firmware(tag, name):
    gold = GOLD[tag]
    _assert_close(_run(tag, name, gold[f"ctl_fresh_{name}_in"], True), gold[f"ctl_fresh_{name}_out"],
                  f"{tag} {name} fresh")


@pytest.mark.parametrize("tag,name", CASES)
def test_controller_1000_ticks_match_firmware(tag, name):
    gold = GOLD[tag]
    rows = gold[f"ctl_seq_{name}_in"]
    assert rows.shape[0] == 1000 and (rows[:, SP_SIZE - 1] == 1.0).any()  # a level-out is in the sequence
    assert (rows[:, SP_SIZE - 1] == 2.0).any()  # and a stop
    _assert_close(_run(tag, name, rows, False), gold[f"ctl_seq_{name}_out"], f"{tag} {name} sequence")


def test_releases_differ_where_the_table_says():
    """The 2023.02 vectors are not 2026.08's: the pid derivative and the battery law change the numbers."""
    for key in ("ctl_fresh_pid_out", "mix_cf21plus_legacy_out"):
        a, b = GOLD["2023.02"][key], GOLD["2026.08"][key]
        assert np.abs(a - b).max() > 100.0, key


def _chain(tag: str, build: str, mode: str) -> tuple[np.ndarray, np.ndarray]:
    body = VARIANTS["cf2.1+" if build == "cf21plus" else "cf2.1"]
    params = dataclasses.replace(body, firmware=tag).to_array()
    gold = GOLD[tag]
    rows, vbat, want = (gold[f"mix_{build}_{mode}_{k}"].astype(np.float64) for k in ("in", "vbat", "out"))
    got = np.zeros_like(want)
    supply = 4.2  # stabilizer.c batteryCompensation: static float supplyVoltage = 4.2 (2026.08)
    pwm = np.zeros(4)
    for i, (r, v) in enumerate(zip(rows, vbat)):
        distribute(r, params, pwm)
        got[i, 0:4] = pwm
        supply += RELEASES[tag].battery_filter * (v - supply)
        compensate(pwm, supply, params)
        got[i, 4:8] = pwm
        got[i, 16] = cap(pwm)
        got[i, 8:12] = pwm
        got[i, 12:16] = [int(u) >> (16 - PWM_BITS) for u in pwm]
        got[i, 17] = supply
    return got, want


# The force/torque mixer of 2023.02 (a pwm quadratic) is not modelled: its only user, lee, came later.
CHAINS = [(tag, b, m) for tag in RELEASES for b in ("cf21plus", "legacy") for m in ("legacy", "ft")
          if not (tag == "2023.02" and m == "ft")]


@pytest.mark.parametrize("tag,build,mode", CHAINS)
def test_motor_chain_matches_firmware(tag, build, mode):
    got, want = _chain(tag, build, mode)
    assert np.abs(got[:, 0:4] - want[:, 0:4]).max() <= 1.0, "powerDistribution"
    assert np.abs(got[:, 4:8] - want[:, 4:8]).max() <= 1.0, "battery compensation"
    assert np.abs(got[:, 8:12] - want[:, 8:12]).max() <= 1.0, "capped PWM"
    assert np.abs(got[:, 12:16] - want[:, 12:16]).max() <= 1.0, "8-bit motor duty"
    assert np.array_equal(got[:, 16], want[:, 16]), "capped flag"
    np.testing.assert_allclose(got[:, 17], want[:, 17], rtol=1e-6)
    # the vectors cover what they claim: saturation, compensation above 65535, the 2 V cut-off, low battery
    assert want[:, 16].any() and (want[:, 4:8] > 65535).any() and (want[:, 17] < 3.05).any()
    if RELEASES[tag].battery_filter == 1.0:  # 2023.02: unfiltered, and below 2 V the ratios pass uncompensated
        dead = want[:, 17] < 2.0
        assert dead.any() and np.array_equal(want[dead, 4:8], want[dead, 0:4])
    else:  # 2026.08: the filtered supply stays above 2 V; 0 below THRUST_MIN
        assert (want[:, 4:8] == 0).any()


def test_build_constants_are_the_models():
    for build, name in (("cf2.1+", "cf2.1+"), ("legacy", "cf2.1")):
        c, p = META["2026.08"]["builds"][build]["constants"], VARIANTS[name]
        for key, field in (("THRUST_MAX", "thrust_max"), ("THRUST_MIN", "thrust_min"), ("THRUST2TORQUE", "thrust_to_torque"),
                           ("VMOTOR2THRUST0", "vmotor2thrust0"), ("VMOTOR2THRUST3", "vmotor2thrust3"),
                           ("CF_MASS", "mass"), ("ARM_LENGTH", "arm_length")):
            assert getattr(p, field) == pytest.approx(c[key], rel=1e-6), f"{name}.{field} vs {build} {key}"


def test_2023_mellinger_mass_default_is_the_releases_cf_mass():
    c = META["2023.02"]["builds"]["cf2.1+"]["constants"]
    assert c["THRUST_MAX"] is None  # no platform thrust constants before the 2025 rework
    mass = get_controller("mellinger").default_gains(RELEASES["2023.02"])[0]
    assert mass == pytest.approx(c["CF_MASS"], rel=1e-6) and mass != get_controller("mellinger").default_gains()[0]
