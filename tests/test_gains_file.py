"""GAINS.toml: the firmware's real parameter names, refused faults (exit 2), and `--gains` changing a run."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.firmware_params import FIRMWARE_PARAMS
from hil.cli import main
from hil.inputs.gains import load_gains, render_gains
from trajectories.errors import InputError

FIRMWARE_NAMES = {line.strip() for line in (Path(__file__).parent / "data" / "crazyflie_firmware_params.txt")
                  .read_text().splitlines() if line.strip() and not line.startswith("#")}


@pytest.mark.unit
def test_every_name_is_a_real_firmware_parameter_of_an_existing_emulated_gain():
    for controller, table in FIRMWARE_PARAMS.items():
        gains = {g.name for g in CONTROLLERS[controller].gains}
        for fw, gain in table.items():
            assert fw in FIRMWARE_NAMES, f"{fw} is not a parameter of crazyflie-firmware"
            assert gain in gains, f"{controller}: {fw} maps to unknown gain {gain}"
    # the names the contract quotes
    assert FIRMWARE_PARAMS["pid"]["posCtlPid.xKp"] == "CF_PID_XY_KP"
    assert FIRMWARE_PARAMS["mellinger"]["ctrlMel.kp_xy"] == "CF_MEL_KP_XY"
    assert FIRMWARE_PARAMS["lee"]["ctrlLee.Kpos_Px"] == "CF_LEE_KP_XY"


@pytest.mark.unit
def test_render_then_load_round_trips_in_firmware_names(tmp_path):
    text = render_gains({"pid": {"CF_PID_XY_KP": 2.5, "CF_PID_VZ_KI": 12.0}, "lee": {"CF_LEE_KR_Z": 0.009}},
                        header="a test")
    assert '"posCtlPid.xKp" = 2.5' in text and '"posCtlPid.yKp" = 2.5' in text and "[lee]" in text
    path = tmp_path / "g.toml"
    path.write_text(text)
    g = load_gains(path)
    assert g.model_gains("pid") == {"CF_PID_XY_KP": 2.5, "CF_PID_VZ_KI": 12.0}
    assert g.model_gains("lee") == {"CF_LEE_KR_Z": 0.009}
    assert g.model_gains("mellinger") == {}


@pytest.mark.unit
def test_bare_dotted_keys_mean_the_same(tmp_path):
    path = tmp_path / "g.toml"
    path.write_text("[mellinger]\nctrlMel.kp_xy = 0.5\nctrlMel.kd_z = 0.3\n")
    assert load_gains(path).model_gains("mellinger") == {"CF_MEL_KP_XY": 0.5, "CF_MEL_KD_Z": 0.3}


@pytest.mark.parametrize("text, needle", [
    ("[pid]\n\"posCtlPid.xKq\" = 1.0\n", "[pid] posCtlPid.xKq: unknown parameter"),
    ("[pid]\n\"posCtlPid.xKff\" = 1.0\n", "[pid] posCtlPid.xKff: unknown parameter"),  # a firmware name, not modelled
    ("[pid]\n\"ctrlMel.kp_xy\" = 1.0\n", "[pid] ctrlMel.kp_xy: unknown parameter"),
    ("[brescianini]\n\"x\" = 1.0\n", "[brescianini]: unknown controller"),
    ("[pid]\n\"posCtlPid.xKp\" = \"two\"\n", "posCtlPid.xKp: must be a finite number"),
    ("[pid]\n\"posCtlPid.xKp\" = nan\n", "posCtlPid.xKp: must be a finite number"),
    ("[pid]\n\"posCtlPid.xKp\" = 2.0\n\"posCtlPid.yKp\" = 3.0\n", "one gain for both (CF_PID_XY_KP)"),
    ("[pid\n", "Expected ']'"),
])
@pytest.mark.unit
def test_faults_are_refused_naming_file_and_key(tmp_path, text, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_gains(path)
    assert needle in str(err.value) and str(path) in str(err.value)


@pytest.mark.integration
def test_simulate_refuses_a_bad_gains_file_with_one_line_and_exit_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[lee]\n\"ctrlLee.Kpos_Q\" = 1.0\n")
    proc = subprocess.run([sys.executable, "-m", "hil", "simulate", "S9-T2", "--controller", "lee", "--gains",
                           str(path), "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: ") and "ctrlLee.Kpos_Q" in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.sim
def test_gains_change_the_simulated_flight_and_other_controllers_tables_do_not(tmp_path, capsys):
    def scores(args, name):
        assert main(["simulate", "S9-T2", "--controller", "pid", "--out", str(tmp_path / name), *args]) == 0
        m = json.loads((tmp_path / name / "metrics.json").read_text())
        return m["mse"], m["lag_s"]

    other = tmp_path / "other.toml"
    other.write_text("[lee]\n\"ctrlLee.Kpos_Px\" = 12.0\n")
    soft = tmp_path / "soft.toml"
    soft.write_text("[pid]\n\"posCtlPid.xKp\" = 1.0\n\"posCtlPid.yKp\" = 1.0\n")
    base = scores([], "base")
    assert scores(["--gains", str(other)], "other") == base
    mse, lag = scores(["--gains", str(soft)], "soft")
    assert mse["x"] != base[0]["x"] and mse["z"] == pytest.approx(base[0]["z"], rel=0.05)  # x/y gain: z barely moves
    assert lag["x"] > base[1]["x"] + 0.03  # half the position gain (the least the vehicle accepts): it lags more
