"""3D trajectories: CSV v2 (t,x,y,z), placement, the fence, the feasible reference and scoring in y.

A planar trajectory (v1, y None) must stay exactly what it was: same file bytes, same placement,
same metrics.json keys. A 3D one (v2) has its lateral y placed like x and z, fenced, planned and scored.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hil.cli import main
from hil.replay.tracking import feasible_limits
from safety.feasible import feasible_reference
from safety.placement import place
from safety.profile import LabProfile, Placement
from trajectories import load_trajectory
from trajectories.csvio import MAGIC, MAGIC_V2, format_csv, parse_csv_text, read_csv, write_csv
from trajectories.dataset import bundled_ids, data_path
from trajectories.errors import InputError
from trajectories.importers import import_file
from trajectories.smoothing import smooth
from trajectories.trajectory import Trajectory

HEAD_V2 = f"{MAGIC_V2}\n# id: k3\n# fps: 30\n# source: test\nt,x,y,z\n"


def kick_3d(seconds: float = 4.0, y_amp: float = 0.04, fps: float = 30.0) -> Trajectory:
    """Return a gentle 3D kick: x and y swing half a hertz apart in phase, z lifts (m)."""
    t = np.arange(0.0, seconds, 1.0 / fps)
    ramp = np.minimum(1.0, t)  # starts at rest
    return Trajectory(t=t, x=0.04 * ramp * np.sin(2 * math.pi * 0.5 * t), z=0.03 * (1 - np.cos(2 * math.pi * 0.4 * t)),
                      fps=fps, id="kick3d", source="synthetic", y=y_amp * ramp * np.sin(2 * math.pi * 0.5 * t + 1.0))


@pytest.mark.unit
def test_a_v2_file_round_trips_with_its_y_column(tmp_path):
    traj = kick_3d()
    path = tmp_path / "k.csv"
    write_csv(traj, path)
    text = path.read_text()
    assert text.startswith(MAGIC_V2 + "\n") and "\nt,x,y,z\n" in text
    back = read_csv(path)
    assert back.is_3d and back.n == traj.n
    np.testing.assert_allclose(back.y, traj.y, atol=5e-7)  # 6 decimals
    np.testing.assert_allclose(back.x, traj.x, atol=5e-7)
    assert format_csv(back) == text  # regeneration is byte-stable


@pytest.mark.unit
def test_a_v2_file_is_read_by_the_slow_path_too():
    # a blank field forces the per-line reader; it must name the y column
    with pytest.raises(InputError, match=r"k.csv:7: column y: '\(empty\)' is not a number"):
        parse_csv_text(HEAD_V2 + "0,0,0,0\n0.1,0,,0\n", "k.csv")
    got = parse_csv_text(HEAD_V2 + "0,0,0,0\n0.1,0.01,-0.02,0.03\n", "k.csv")
    assert got.y.tolist() == [0.0, -0.02] and got.z.tolist() == [0.0, 0.03]


@pytest.mark.unit
@pytest.mark.parametrize("body, line, message", [
    ("0,0,0,0\n0.1,0,2000,0\n", 7, "column y: 2000 m is beyond the +-1000 m an ankle can move (unit mistake?)"),
    ("0,0,0,0\n0.1,0,0\n", 7, "expected 4 columns (t,x,y,z), got 3"),
    ("0,0,0,0\n0.1,0,nan,0\n", 7, "column y: non-finite value 'nan'"),
])
def test_bad_v2_rows_are_one_error_naming_the_line(body, line, message):
    with pytest.raises(InputError) as err:
        parse_csv_text(HEAD_V2 + body, "k.csv")
    assert str(err.value) == f"k.csv:{line}: {message}"


@pytest.mark.unit
def test_a_v2_header_must_be_t_x_y_z_and_v1_must_stay_t_x_z():
    with pytest.raises(InputError, match=r"k.csv:5: header must be 't,x,y,z'"):
        parse_csv_text(HEAD_V2.replace("t,x,y,z", "t,x,z") + "0,0,0\n0.1,0,0\n", "k.csv")
    with pytest.raises(InputError, match=r"k.csv:2: header must be 't,x,z'"):
        parse_csv_text(f"{MAGIC}\nt,x,y,z\n0,0,0,0\n0.1,0,0,0\n", "k.csv")
    with pytest.raises(InputError, match=r"k.csv:1: expected '# kickflight-trajectory v1' as the first line "
                                         r"\(or '# kickflight-trajectory v2'\)"):
        parse_csv_text("# kickflight-trajectory v3\nt,x,z\n", "k.csv")


@pytest.mark.unit
def test_every_bundled_trial_is_still_v1_and_byte_identical_when_written_again():
    for tid in bundled_ids():
        path = data_path(tid)
        traj = read_csv(path)
        assert traj.y is None and not traj.is_3d
        assert format_csv(traj) == path.read_text(), tid


@pytest.mark.unit
def test_placement_scales_y_like_x_and_z_and_keeps_a_planar_y_at_the_origin():
    profile = LabProfile(placement=Placement(origin=(0.1, -0.2, 1.0), scale=2.0))
    traj = kick_3d()
    pos = place(traj, profile).pos
    np.testing.assert_allclose(pos[:, 1], -0.2 + 2.0 * (traj.y - traj.y[0]))
    np.testing.assert_allclose(pos[:, 0], 0.1 + 2.0 * (traj.x - traj.x[0]))
    flat = Trajectory(t=traj.t, x=traj.x, z=traj.z, fps=traj.fps, id="flat", source="synthetic")
    assert np.all(place(flat, profile).pos[:, 1] == -0.2)
    sm = smooth(traj)
    assert sm.vy is not None and np.max(np.abs(sm.vy)) == pytest.approx(0.04 * math.pi, rel=0.15)
    assert smooth(flat).vy is None and np.array_equal(smooth(flat).vx, sm.vx)  # x is untouched by y's pass


@pytest.mark.unit
def test_the_feasible_reference_plans_y_within_the_speed_limit_by_norm():
    profile = LabProfile()
    t = np.arange(0.0, 3.0, 1.0 / 30)
    fast = Trajectory(t=t, x=0.12 * np.sin(2 * math.pi * 1.2 * t), z=0.0 * t, fps=30, id="f", source="s",
                      y=0.12 * np.cos(2 * math.pi * 1.2 * t) - 0.12)  # a circle at 0.9 m/s per axis: 1.28 m/s
    placed = place(fast, profile)
    fp = feasible_reference(placed.t, placed.pos, profile, feasible_limits(profile))
    speed = np.linalg.norm(fp.vel, axis=1)
    assert speed.max() <= profile.limits.max_speed * (1 + 1e-3)
    assert np.ptp(fp.pos[:, 1]) > 0.15  # y is flown, not held
    assert fp.max_deviation_m > 0.01  # and shaped: the circle is too fast


@pytest.mark.unit
def test_check_refuses_a_3d_trajectory_that_leaves_the_fence_in_y(tmp_path, capsys):
    src = tmp_path / "wide.csv"
    write_csv(kick_3d(y_amp=0.95), src)  # the default fence's inner box ends at y = +-0.9 m
    assert main(["check", str(src), "--controller", "pid"]) == 3
    cap = capsys.readouterr()
    assert "violation: fence: y = " in cap.out and "is beyond 0.900 m (fence max 1 m, margin 0.1 m)" in cap.out
    error = [ln for ln in cap.err.splitlines() if ln.startswith("error:")]
    assert len(error) == 1 and "refused by the safety check: fence: y = " in error[0]


@pytest.mark.sim
def test_simulate_tracks_y_as_well_as_x(tmp_path, capsys):
    src = tmp_path / "k3.csv"
    write_csv(kick_3d(seconds=6.0), src)
    out = tmp_path / "run"
    assert main(["simulate", str(src), "--controller", "mellinger", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert [ln.split()[0] for ln in printed.splitlines()[2:5]] == ["x", "y", "z"]
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["mse"]) == set(m["dtw"]) == set(m["lag_s"]) == {"x", "y", "z"}
    # the vehicle's x and y loops are the same: y is tracked about as well as x (equal amplitudes here)
    assert m["mse"]["y"] < 2.0 * m["mse"]["x"] and m["mse"]["x"] < 2.0 * m["mse"]["y"]
    assert abs(m["lag_s"]["y"] - m["lag_s"]["x"]) < 0.1
    rows = np.loadtxt(out / "flight.csv", delimiter=",", skiprows=1)
    assert np.ptp(rows[:, 2]) > 0.07 and np.ptp(rows[:, 5]) > 0.05  # ref_y and the vehicle's y both swing
    assert "| | x | y | z |" in (out / "report.md").read_text()
    (out / "report.md").unlink()
    (out / "plots" / "tracking.png").unlink()
    assert main(["report", str(out)]) == 0  # re-rendered from the run directory: y again
    assert "| | x | y | z |" in (out / "report.md").read_text() and (out / "plots" / "tracking.png").is_file()


@pytest.mark.sim
def test_a_planar_trial_keeps_metrics_json_on_x_and_z(tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "S3-T3", "--controller", "pid", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert list(m["mse"]) == list(m["dtw"]) == list(m["lag_s"]) == ["x", "z"]
    assert load_trajectory("S3-T3").y is None


@pytest.mark.sim
def test_feedforward_carries_y_velocity_and_acceleration(tmp_path):
    from hil.replay.plan import build_plan

    plan = build_plan(kick_3d(), LabProfile(), feedforward=True, controller="mellinger")
    assert plan.vel is not None and plan.acc is not None
    assert np.abs(plan.vel[:, 1]).max() > 0.05 and np.abs(plan.acc[:, 1]).max() > 0.1
    flat = build_plan(Trajectory(t=kick_3d().t, x=kick_3d().x, z=kick_3d().z, fps=30, id="f", source="s"),
                      LabProfile(), feedforward=True, controller="mellinger")
    assert flat.vel is not None and np.all(flat.vel[:, 1] == 0.0) and np.all(flat.pos[:, 1] == flat.pos[0, 1])


def _c3d_3d(path, traj, ezc3d):
    """Write ``traj``'s 3D path as Vicon would (mm, z up) for marker LANK, beside a knee; frame 7 unseen."""
    pts = np.zeros((4, 2, traj.n))
    pts[3] = 1.0
    pts[:3, 1] = np.vstack([700.0 + traj.x * 1000, -150.0 + traj.y * 1000, 90.0 + traj.z * 1000])
    pts[:3, 0] = pts[:3, 1] + 80.0
    pts[:3, 1, 7] = np.nan
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [traj.fps]
    c["parameters"]["POINT"]["LABELS"]["value"] = ["LKNE", "LANK"]
    c.add_parameter("POINT", "UNITS", ["mm"])
    c["data"]["points"] = pts
    c.write(str(path))
    return path


@pytest.mark.unit
def test_a_c3d_marker_imported_with_three_axes_is_a_v2_trajectory(tmp_path, capsys):
    ezc3d = pytest.importorskip("ezc3d")
    traj = kick_3d()
    src = _c3d_3d(tmp_path / "kick.c3d", traj, ezc3d)
    out = tmp_path / "kick.csv"
    assert main(["trajectories", "import", str(src), "--format", "c3d", "--leg", "left", "--axes", "x,y,z",
                 "-o", str(out)]) == 0
    assert "(3D, CSV v2)" in capsys.readouterr().out
    assert out.read_text().startswith(MAGIC_V2 + "\n")
    got = read_csv(out)
    keep = np.arange(traj.n) != 7  # bridged
    for axis in ("x", "y", "z"):  # float32 mm in the file, 1 um in the CSV
        np.testing.assert_allclose(getattr(got, axis)[keep], getattr(traj, axis)[keep], atol=2e-6)
    assert got.metadata["bridged_frames"] == "1" and "off_plane_axis" not in got.metadata
    # a y-up export, lateral the file's -z: the same kick
    planar = import_file(str(src), "c3d", fps=None, leg="left")  # today's default: x,z, planar
    assert planar.y is None and planar.metadata["off_plane_axis"] == "y"
    turned = import_file(str(src), "c3d", fps=None, leg="left", axes="y,-x,z")
    np.testing.assert_allclose(turned.y[keep], -traj.x[keep], atol=2e-6)


@pytest.mark.unit
def test_three_axes_must_be_three_different_ones():
    with pytest.raises(InputError, match=r"--axes 'x,y,y': two different lab axes .* or all three for a 3D "
                                         r"trajectory: horizontal, lateral, up"):
        import_file("nowhere.c3d", "c3d", fps=None, leg="left", axes="x,y,y")


@pytest.mark.unit
def test_a_deeplabcut_3d_file_with_three_axes_keeps_the_depth_as_y(tmp_path):
    traj = kick_3d()
    lines = ["scorer,DLC_3D,DLC_3D,DLC_3D", "bodyparts,ankle,ankle,ankle", "coords,x,y,z"]
    for k in range(traj.n):  # camera 1's frame: x right, y down, z away (the lateral here), mm
        lines.append(f"{k},{20 + traj.x[k] * 1000:.4f},{-35 - traj.z[k] * 1000:.4f},{640 + traj.y[k] * 1000:.4f}")
    src = tmp_path / "kick_DLC_3D.csv"
    src.write_text("\n".join(lines) + "\n")
    got = import_file(str(src), "dlc", fps=30, m_per_px=0.001, axes="x,z,-y")
    np.testing.assert_allclose(got.y, traj.y, atol=1e-6)
    np.testing.assert_allclose(got.z, traj.z, atol=1e-6)
    assert got.metadata["dlc_axes"] == "x,z,-y"


@pytest.mark.unit
def test_the_guard_limits_a_3d_step_by_its_norm_and_fences_y():
    from safety.guard import Guard

    profile = LabProfile()
    t = np.arange(0.0, 2.0, 1.0 / 30)
    pos = np.zeros((t.size, 3))
    pos[:, 2] = 1.0
    pos[:, 0] = np.where(t > 0.5, 0.3, 0.0)  # a 0.3 m jump in x and y together
    pos[:, 1] = np.where(t > 0.5, 0.3, 0.0)
    pos[-5:, 1] = 1.5  # and then beyond the fence in y
    out = Guard(profile).apply_path(t, pos)
    step = np.linalg.norm(np.diff(out.pos, axis=0), axis=1) / np.diff(t)
    assert step.max() <= profile.limits.max_speed * (1 + 1e-9)
    head = out.pos[:-5]
    assert np.abs(head[:, 0] - head[:, 1]).max() < 1e-12  # the jump is approached along its diagonal
    assert 0.28 < head[-1, 1] <= 0.3  # nearly there after 1 s (the catch-up time constant)
    assert out.pos[:, 1].max() <= profile.fence.inner_max[1] and out.stats.breaches == 5  # y beyond: a breach


@pytest.mark.sim
def test_learning_corrects_y_too():
    from hil.batch.learn import learn_emulator

    result = learn_emulator(kick_3d(), LabProfile(), "mellinger", iterations=2)
    first, last = result.history[0], result.history[-1]
    assert first.mse_y is not None and last.mse_y < 0.8 * first.mse_y  # y improves as x does
    assert last.mse_x < first.mse_x
    assert np.abs(result.correction.delta[:, 1]).max() > 0.0
