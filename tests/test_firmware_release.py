"""Issue 23 item 1: ``[vehicle] firmware`` picks a crazyflie-firmware release by its tag.

The numbers of each release are pinned by its golden vectors (test_firmware_golden.py);
these tests pin the selection: the key's parsing and errors, what a release changes in
the loop, and the paper's vehicle example.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.mixer import compensate
from firmware_model.crazyflie.params import crazyflie2
from firmware_model.crazyflie.release import DEFAULT_RELEASE, RELEASES, release
from firmware_model.crazyflie.simulator import Simulator
from hil.batch.simulate import vehicle_params
from hil.cli import main as hil_main
from hil.rundir.params import simulate_record
from safety.profile import load_profile
from trajectories.errors import InputError

pytestmark = pytest.mark.unit

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "paper_vehicle.toml"


def test_the_default_release_is_2026_08_and_every_release_names_its_tag():
    assert DEFAULT_RELEASE == "2026.08" and crazyflie2().firmware == "2026.08"
    assert all(r.tag == tag for tag, r in RELEASES.items())
    assert crazyflie2().with_overrides({"firmware": "2023.02"}).firmware == "2023.02"


@pytest.mark.parametrize("body, expected", [
    ('[vehicle]\nfirmware = "2024.10"\n',
     r"^error: .*lab\.toml: \[vehicle\]\.firmware: unsupported firmware release '2024\.10' "
     r"\(supported: 2023\.02, 2026\.08\)$"),
    ("[vehicle]\nfirmware = 2023.02\n",
     r"^error: .*lab\.toml: \[vehicle\] firmware: must be a release tag in quotes such as \"2026\.08\""),
])
def test_hil_simulate_refuses_a_bad_firmware_with_one_line_and_exit_2(tmp_path, capsys, body, expected):
    lab = tmp_path / "lab.toml"
    lab.write_text(body)
    rc = hil_main(["simulate", "S2-T4", "--controller", "pid", "--profile", str(lab), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and re.search(expected, err[0]), err
    assert not (tmp_path / "r").exists()


def test_lee_is_refused_under_a_release_without_it():
    with pytest.raises(InputError, match=r"lee: not in crazyflie-firmware 2023\.02 .*its controllers: pid, mellinger"):
        Simulator(crazyflie2().with_overrides({"firmware": "2023.02"}), "lee")
    sim = Simulator(crazyflie2().with_overrides({"firmware": "2023.02"}), "pid")
    with pytest.raises(InputError, match=r"lee: not in crazyflie-firmware 2023\.02"):
        sim.set_controller("lee")
    with pytest.raises(InputError, match=r"--tag: unsupported firmware release"):
        release("2023", where="--tag")


def test_2023_mellinger_assumes_27_g_unless_the_gains_say_otherwise():
    sim = Simulator(crazyflie2().with_overrides({"firmware": "2023.02"}), "mellinger")
    assert sim.gains()["CF_MEL_MASS"] == 0.027
    assert Simulator(crazyflie2(), "mellinger").gains()["CF_MEL_MASS"] == 0.029
    sim.set_controller("mellinger", [0.031] + list(sim.gains().values())[1:])
    assert sim.gains()["CF_MEL_MASS"] == 0.031


def test_2023_battery_law_turns_down_above_its_60_g_scale():
    """motors.c of 2023.02: v = -0.0006239 t^2 + 0.088 t peaks at t = 70.5 g, so a larger command gets less."""
    p = crazyflie2().with_overrides({"firmware": "2023.02"}).to_array()
    out = []
    for ratio in (40000.0, 65535.0, 77000.0, 120000.0, 200000.0):
        pwm = np.full(4, ratio)
        compensate(pwm, 3.7, p)
        out.append(pwm[0])
    assert out[0] < out[1] < out[2] and out[3] < out[2] and out[4] < 0.0  # negative: the cap then gives 0
    pwm = np.full(4, 40000.0)
    compensate(pwm, 1.9, p)  # below 2 V: passed through, not zeroed as in 2026.08
    assert pwm[0] == 40000.0


def test_a_release_changes_the_flight_and_the_run_records_it():
    def hover_z(tag: str) -> float:
        sim = Simulator(crazyflie2().with_overrides({"firmware": tag}), "mellinger")
        sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
        for _ in range(300):
            sim.set_setpoint((0.0, 0.0, 1.0))
            sim.step(10)
        return sim.state().pos[2]

    # the 2023 battery law gives the 29 g vehicle less thrust per command: the Mellinger hovers lower
    assert hover_z("2023.02") < hover_z("2026.08") - 0.005
    record = simulate_record(crazyflie2().with_overrides({"firmware": "2023.02"}), "pid")
    assert record["firmware"] == "2023.02" and "model.firmware" not in record["params"]


def test_paper_vehicle_example_is_a_cf2_0_on_2023_02_with_markers():
    params = vehicle_params(load_profile(str(EXAMPLE)))
    assert params.firmware == "2023.02" and params.thrust_to_torque == pytest.approx(0.005964552)
    assert 0.027 < params.mass <= 0.034  # the bare 27 g plus markers
    text = EXAMPLE.read_text()
    assert text.count("ASSUMPTION") >= 3  # the facts the paper does not give are marked


def test_mass_check_compares_with_the_releases_mellinger_mass():
    from hil.batch.mass import mass_check

    check = mass_check(None, load_profile(str(EXAMPLE)), "mellinger", {}, simulate=False)
    assert check.controller_kg == pytest.approx(0.027) and check.vehicle_kg == pytest.approx(0.030) and check.differs


def test_the_emulated_vehicles_boot_with_the_releases_gain_defaults():
    """The MAVLink and CRTP faces keep their own gain tables (parameters): 2023.02's Mellinger mass is 27 g."""
    from firmware_model.crtp.vehicle import CrtpVehicle
    from firmware_model.px4.stack import EmulatedCrazyflie

    params = crazyflie2().with_overrides({"firmware": "2023.02"})
    assert CrtpVehicle(params=params).gain("mellinger", "CF_MEL_MASS") == 0.027
    assert EmulatedCrazyflie(params, "pid", (0.0, 0.0, 0.0)).get_param("CF_MEL_MASS") == 0.027
    assert EmulatedCrazyflie(crazyflie2(), "pid", (0.0, 0.0, 0.0)).get_param("CF_MEL_MASS") == 0.029
