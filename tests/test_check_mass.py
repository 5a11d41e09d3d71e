"""`hil check`: the vehicle's mass against the controller's model mass (a costed warning, never an exit code).

Each case writes a real trajectory CSV, profile and GAINS.toml into tmp_path
and runs `hil.cli.main`; the cost is two real in-process flights of the trial.
"""

import json

import numpy as np
import pytest

from hil.cli import main

FPS = 30.0


def write_traj(tmp_path, x_peak=0.1, duration=3.0, z_peak=0.0):
    t = np.arange(int(duration * FPS) + 1) / FPS
    bump = (1.0 - np.cos(2.0 * np.pi * t / duration)) / 2.0
    lines = ["# kickflight-trajectory v1", "# id: bump", f"# fps: {FPS:g}", "# source: test", "t,x,z"]
    lines += [f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in zip(t, x_peak * bump, z_peak * bump, strict=True)]
    path = tmp_path / "bump.csv"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def run(capsys, *argv):
    rc = main(["check", *argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.sim
def test_heavier_vehicle_than_mellingers_mass_warns_with_both_mses(tmp_path, capsys):
    traj = write_traj(tmp_path)
    heavy = write(tmp_path, "heavy.toml", "[vehicle]\nmass = 0.032\n")
    rc, out, err = run(capsys, traj, "--profile", heavy, "--controller", "mellinger", "--json")
    assert rc == 0
    (m,) = json.loads(out)["mass"]
    assert m["warning"] is True and m["parameter"] == "ctrlMel.mass" and m["configured"] == "default CF_MASS"
    assert m["vehicle_kg"] == pytest.approx(0.032) and m["controller_kg"] == pytest.approx(0.029)
    for axis in ("x", "z"):
        assert m["mse_configured"][axis] > 0.0 and m["mse_matched"][axis] > 0.0
        assert m["ratio"][axis] == pytest.approx(m["mse_configured"][axis] / m["mse_matched"][axis])
    assert m["ratio"]["z"] > 1.5  # the 3 g the controller does not know about sag the vehicle in z
    (line,) = err.strip().splitlines()
    assert line.startswith("warning: [vehicle] mass 32.0 g but mellinger's ctrlMel.mass is 29.0 g (default CF_MASS)")
    assert f"z MSE {m['ratio']['z']:.2f}x ({m['mse_configured']['z'] * 1e3:.4f} vs " in line
    assert f"x MSE {m['ratio']['x']:.2f}x" in line and "set ctrlMel.mass = 0.032" in line


@pytest.mark.sim
def test_matched_masses_do_not_warn(tmp_path, capsys):
    traj = write_traj(tmp_path)
    heavy = write(tmp_path, "heavy.toml", "[vehicle]\nmass = 0.032\n")
    gains = write(tmp_path, "gains.toml", '[mellinger]\n"ctrlMel.mass" = 0.032\n[lee]\n"ctrlLee.mass" = 0.0315\n')
    rc, out, err = run(capsys, traj, "--profile", heavy, "--gains", gains, "--json")
    assert rc == 0 and err == ""
    by = {m["controller"]: m for m in json.loads(out)["mass"]}
    assert set(by) == {"pid", "mellinger", "lee"}
    assert by["mellinger"]["configured"] == f"from {gains}" and by["lee"]["controller_kg"] == pytest.approx(0.0315)
    for c in ("mellinger", "lee"):  # within 1 g: no warning, nothing simulated
        assert by[c]["warning"] is False and by[c]["mse_configured"] is None and by[c]["ratio"] is None
    assert by["pid"]["parameter"] is None and "thrustBase" in by["pid"]["note"] and by["pid"]["warning"] is False
    rc, out, err = run(capsys, traj)  # the defaults: a 29 g vehicle, controllers assuming CF_MASS 29 g
    assert rc == 0 and err == "" and "verdict: PASS" in out


@pytest.mark.sim
def test_the_mass_warning_leaves_the_exit_code_alone(tmp_path, capsys):
    heavy = write(tmp_path, "heavy.toml", "[vehicle]\nmass = 0.032\n")
    rc, out, err = run(capsys, write_traj(tmp_path), "--profile", heavy, "--controller", "lee")
    assert rc == 0 and "verdict: PASS" in out
    assert err.startswith("warning: [vehicle] mass 32.0 g but lee's ctrlLee.mass is 29.0 g") and "z MSE" in err
    # A refused trial (through the ceiling) still exits 3, warned without a simulation of it.
    rc, out, err = run(capsys, write_traj(tmp_path, z_peak=1.2), "--profile", heavy, "--controller", "lee", "--json")
    assert rc == 3
    (m,) = json.loads(out)["mass"]
    assert m["warning"] is True and m["mse_configured"] is None
    assert "warning: [vehicle] mass 32.0 g but lee's ctrlLee.mass is 29.0 g" in err and "MSE" not in err.split("\n")[0]
