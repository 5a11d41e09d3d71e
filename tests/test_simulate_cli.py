"""`hil simulate`: a short trial writes a complete run directory; bad inputs are one `error:` line, exit 2."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.cli import main
from hil.rundir.directory import read_flight_csv
from trajectories import load_trajectory
from trajectories.csvio import write_csv
from trajectories.trajectory import Trajectory


@pytest.mark.integration
def test_simulate_a_bundled_trial_writes_a_complete_run_directory(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "hil", "simulate", "S9-T2", "--controller", "pid", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "MSE [1e-3 m^2]" in proc.stdout and str(out) in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == ["flight.csv", "metrics.json", "params.json", "plots", "report.md"]
    assert len(list((out / "plots").glob("*.png"))) == 3
    traj = load_trajectory("S9-T2")
    m = json.loads((out / "metrics.json").read_text())
    assert (m["trajectory"], m["controller"], m["mode"], m["vehicle"]) == ("S9-T2", "pid", "position", "in-process")
    assert m["samples"] == traj.n and m["setpoint_rate_hz"] == pytest.approx(traj.fps)
    assert m["send_jitter_ms"] == {"p50": None, "p99": None, "max": None}
    flight = read_flight_csv(out / "flight.csv")
    assert flight.n == traj.n and flight.t[0] == 0.0
    # placement per the default profile: the first sample lands on the origin (0, 0, 1)
    assert flight.ref[0].tolist() == [0.0, 0.0, 1.0]
    assert np.allclose(flight.ref[:, 0], traj.x - traj.x[0], atol=1e-6)
    # the vehicle flies: it starts at the origin and follows (error well under the kick's size)
    assert np.abs(flight.meas[0] - flight.ref[0]).max() < 0.03
    assert m["mse"]["z"] < 0.1 * np.var(flight.ref[:, 2]) + 1e-3


@pytest.mark.sim
def test_simulate_a_csv_trajectory_with_feedforward(tmp_path, capsys):
    t = np.arange(0, 3, 1 / 30)
    traj = Trajectory(t=t, x=0.02 * np.sin(2 * t), z=0.03 * (1 - np.cos(2 * t)), fps=30.0, id="wave", source="test")
    path = tmp_path / "wave.csv"
    write_csv(traj, path)
    out = tmp_path / "ff"
    assert main(["simulate", str(path), "--controller", "mellinger", "--feedforward", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert (m["trajectory"], m["mode"], m["samples"]) == ("wave", "feedforward", t.size)
    assert m["mse"]["x"] < 1e-4


def _one_error(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err
    return rc, err[0]


@pytest.mark.unit
def test_unknown_trial_is_exit_2(tmp_path, capsys):
    rc, msg = _one_error(["simulate", "S99-T9", "--controller", "pid", "--out", str(tmp_path / "r")], capsys)
    assert rc == 2 and "S99-T9" in msg
    assert not (tmp_path / "r").exists()


@pytest.mark.unit
def test_unknown_controller_is_exit_2(tmp_path, capsys):
    rc, msg = _one_error(["simulate", "S9-T2", "--controller", "bangbang", "--out", str(tmp_path / "r")], capsys)
    assert rc == 2 and "bangbang" in msg and "mellinger" in msg
    assert not (tmp_path / "r").exists()


@pytest.mark.unit
def test_bad_profile_is_exit_2_naming_the_file_and_key(tmp_path, capsys):
    prof = tmp_path / "lab.toml"
    prof.write_text("[fence]\nmin = [-1.0, -1.0, 0.2]\nmax = [1.0, 1.0, 2.0]\nmragin = 0.1\n")
    rc, msg = _one_error(["simulate", "S9-T2", "--controller", "pid", "--profile", str(prof)], capsys)
    assert rc == 2 and "lab.toml" in msg and "mragin" in msg
    prof.write_text("[vehicle]\nmas = 0.03\n")
    rc, msg = _one_error(["simulate", "S9-T2", "--controller", "pid", "--profile", str(prof)], capsys)
    assert rc == 2 and "lab.toml" in msg and "mas" in msg


@pytest.mark.sim
def test_vehicle_override_from_the_profile_changes_the_flight(tmp_path):
    prof = tmp_path / "heavy.toml"
    prof.write_text("[vehicle]\nmass = 0.034\n")
    base, heavy = tmp_path / "base", tmp_path / "heavy"
    assert main(["simulate", "S9-T2", "--controller", "pid", "--out", str(base)]) == 0
    assert main(["simulate", "S9-T2", "--controller", "pid", "--profile", str(prof), "--out", str(heavy)]) == 0
    a = read_flight_csv(base / "flight.csv")
    b = read_flight_csv(heavy / "flight.csv")
    assert np.array_equal(a.ref, b.ref) and not np.array_equal(a.meas, b.meas)
