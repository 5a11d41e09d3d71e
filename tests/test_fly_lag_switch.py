"""`hil fly --lag-switch`: the windowed DTW lag switches the emulated vehicle's controller in flight, logged and reported."""

import numpy as np
import pytest
from fly_support import fly, metrics

from hil.cli import main
from trajectories.csvio import write_csv
from trajectories.trajectory import Trajectory


@pytest.mark.e2e
def test_lag_above_the_threshold_switches_the_controller_in_flight(tmp_path, instance):
    # 5 s of 1 Hz kicks: pid lags them by ~0.5 s, so the first full 3 s window switches
    t = np.arange(0, 5, 1 / 30)
    traj = Trajectory(t=t, x=0.03 * np.sin(2 * np.pi * t), z=0.03 * (1 - np.cos(2 * np.pi * t)), fps=30.0,
                      id="kicks", source="test")
    write_csv(traj, tmp_path / "kicks.csv")
    out = tmp_path / "run"
    code, stdout, stderr = fly(out, "--controller", "pid", "--lag-switch", "0.3", instance=instance, speed=3.0,
                               trial=str(tmp_path / "kicks.csv"))
    assert code == 0, stderr
    assert "lag switch at t=" in stderr and "pid -> mellinger" in stderr
    ls = metrics(out)["lag_switch"]
    first = ls["switches"][0]
    assert first["from_controller"] == "pid" and first["to_controller"] == "mellinger"
    assert first["t"] >= 2.9 and max(v for v in (first["lag_x"], first["lag_z"]) if v is not None) > 0.3
    assert "lag_switch" in (out / "report.md").read_text()
    assert metrics(out)["fly"]["start_error_m"] <= 0.002 + 1e-9  # settled start


@pytest.mark.unit
def test_a_vehicle_that_cannot_switch_is_refused_exit_2(tmp_path, capsys):
    rc = main(["fly", "S2-T4", "--vehicle", "udpin:127.0.0.1:14999", "--lag-switch", "0.3", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--lag-switch" in err[0] and "cannot switch" in err[0]
    assert not (tmp_path / "r").exists()
