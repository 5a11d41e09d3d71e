"""`hil fly` of a 3D trajectory (CSV v2) on the emulated vehicle over MAVLink: y flown, recorded, scored; refused
before anything starts when y leaves the fence."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from fly_support import ROOT, assert_valid_run_dir, env, flight_rows, hil, tlog_messages
from test_trajectories_3d import kick_3d

from trajectories.csvio import write_csv


@pytest.mark.e2e
def test_a_3d_trajectory_flown_over_mavlink_follows_y(tmp_path, instance):
    src = tmp_path / "kick3d.csv"
    write_csv(kick_3d(seconds=4.0), src)  # 4 s: x and y swing 40 mm, z lifts 60 mm
    out = tmp_path / "run"
    proc = subprocess.run(hil("fly", str(src), "--vehicle", "emulated", "--controller", "mellinger", "--instance",
                              str(instance), "--speed", "5", "--out", str(out)),
                          cwd=ROOT, env=env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    printed = [ln.split()[0] for ln in proc.stdout.splitlines() if ln[:2] in ("x ", "y ", "z ")]
    assert printed == ["x", "y", "z"]  # the summary table has a y row
    m = assert_valid_run_dir(out)
    assert set(m["mse"]) == set(m["dtw"]) == set(m["lag_s"]) == {"x", "y", "z"}
    rows = np.asarray(flight_rows(out))
    ref_y, meas_y = rows[:, 2], rows[:, 5]
    assert np.ptp(ref_y) > 0.07  # the reference moves in y (0 at the origin, +-40 mm)
    assert np.corrcoef(ref_y[:-15], meas_y[15:])[0, 1] > 0.9  # the vehicle follows, about 0.45 s behind
    assert np.ptp(meas_y) > 0.05
    assert m["mse"]["y"] < 3.0 * m["mse"]["x"]  # y is tracked about as well as x (the same loop)
    _, setpoints = tlog_messages(out / "session.tlog")
    east = np.array([sp.y for sp in setpoints])  # NED y is the lab's x; NED x is the lab's y
    north = np.array([sp.x for sp in setpoints])
    assert np.ptp(north) > 0.07 and np.ptp(east) > 0.07  # the stream carried y


@pytest.mark.integration
def test_fly_refuses_a_3d_trajectory_leaving_the_fence_in_y_before_anything_starts(tmp_path, instance):
    src = tmp_path / "wide.csv"
    write_csv(kick_3d(y_amp=0.95), src)
    out = tmp_path / "run"
    proc = subprocess.run(hil("fly", str(src), "--vehicle", "emulated", "--instance", str(instance), "--out", str(out)),
                          cwd=ROOT, env=env(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: kick3d: refused by the safety check: fence: y = "), lines
    assert not out.exists()
