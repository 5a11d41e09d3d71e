"""firmware_model/crazyflie against the real crazyflie-firmware: golden vectors from tools/firmware_golden.py.

The vectors (tests/data/firmware_golden.npz, commit in firmware_golden_meta.json) were
produced by compiling the firmware's own controller, mixer and motor-chain sources; no
compiler is needed here. Targets (issue 13): controllers within 1e-4 relative (of the
output's scale: the channel's largest magnitude in the set, so a value crossing zero is
not divided by ~0), motor PWM within 1 count.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.commander import SP_SIZE
from firmware_model.crazyflie.controllers import get_controller
from firmware_model.crazyflie.mixer import CTL_SIZE, cap, compensate, distribute
from firmware_model.crazyflie.params import BATTERY_FILTER, PWM_BITS, VARIANTS

pytestmark = pytest.mark.unit

DATA = Path(__file__).parent / "data"
GOLD = np.load(DATA / "firmware_golden.npz")
META = json.loads((DATA / "firmware_golden_meta.json").read_text())
CONTROLLERS = ("pid", "mellinger", "lee")
REL = 1e-4


def _run(name: str, rows: np.ndarray, fresh: bool) -> np.ndarray:
    spec = get_controller(name)
    g = spec.default_gains()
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


def test_vectors_name_the_firmware_commit():
    assert len(META["commit"]) == 40 and all(c in "0123456789abcdef" for c in META["commit"])
    assert set(META["controllers"]) == set(CONTROLLERS)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_fresh_matches_firmware(name):
    _assert_close(_run(name, GOLD[f"ctl_fresh_{name}_in"], True), GOLD[f"ctl_fresh_{name}_out"], f"{name} fresh")


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_1000_ticks_match_firmware(name):
    rows = GOLD[f"ctl_seq_{name}_in"]
    assert rows.shape[0] == 1000 and (rows[:, SP_SIZE - 1] == 1.0).any()  # a level-out is in the sequence
    _assert_close(_run(name, rows, False), GOLD[f"ctl_seq_{name}_out"], f"{name} sequence")


def _chain(build: str, mode: str) -> tuple[np.ndarray, np.ndarray]:
    params = VARIANTS["cf2.1+" if build == "cf21plus" else "cf2.1"].to_array()
    rows, vbat, want = (GOLD[f"mix_{build}_{mode}_{k}"].astype(np.float64) for k in ("in", "vbat", "out"))
    got = np.zeros_like(want)
    supply = 4.2  # stabilizer.c batteryCompensation: static float supplyVoltage = 4.2
    pwm = np.zeros(4)
    for i, (r, v) in enumerate(zip(rows, vbat)):
        distribute(r, params, pwm)
        got[i, 0:4] = pwm
        supply += BATTERY_FILTER * (v - supply)
        compensate(pwm, supply, params)
        got[i, 4:8] = pwm
        got[i, 16] = cap(pwm)
        got[i, 8:12] = pwm
        got[i, 12:16] = [int(u) >> (16 - PWM_BITS) for u in pwm]
        got[i, 17] = supply
    return got, want


@pytest.mark.parametrize("build", ["cf21plus", "legacy"])
@pytest.mark.parametrize("mode", ["legacy", "ft"])
def test_motor_chain_matches_firmware(build, mode):
    got, want = _chain(build, mode)
    assert np.abs(got[:, 0:4] - want[:, 0:4]).max() <= 1.0, "powerDistribution"
    assert np.abs(got[:, 4:8] - want[:, 4:8]).max() <= 1.0, "battery compensation"
    assert np.abs(got[:, 8:12] - want[:, 8:12]).max() <= 1.0, "capped PWM"
    assert np.abs(got[:, 12:16] - want[:, 12:16]).max() <= 1.0, "8-bit motor duty"
    assert np.array_equal(got[:, 16], want[:, 16]), "capped flag"
    np.testing.assert_allclose(got[:, 17], want[:, 17], rtol=1e-6)
    # the vectors cover what they claim: saturation, compensation above 65535, the 2 V cut-off, low battery
    assert want[:, 16].any() and (want[:, 4:8] > 65535).any() and (want[:, 4:8] == 0).any()
    assert (want[:, 17] < 3.05).any()


def test_build_constants_are_the_models():
    for build, name in (("cf2.1+", "cf2.1+"), ("legacy", "cf2.1")):
        c, p = META["builds"][build]["constants"], VARIANTS[name]
        for key, field in (("THRUST_MAX", "thrust_max"), ("THRUST_MIN", "thrust_min"), ("THRUST2TORQUE", "thrust_to_torque"),
                           ("VMOTOR2THRUST0", "vmotor2thrust0"), ("VMOTOR2THRUST3", "vmotor2thrust3"),
                           ("CF_MASS", "mass"), ("ARM_LENGTH", "arm_length")):
            assert getattr(p, field) == pytest.approx(c[key], rel=1e-6), f"{name}.{field} vs {build} {key}"
