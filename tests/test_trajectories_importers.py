"""Importers on small files in each tool's real layout; calibration, axis flip, confidence bridging."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.cli import main
from trajectories.csvio import read_csv
from trajectories.errors import InputError
from trajectories.importers import import_file

pytestmark = pytest.mark.unit

# the same ankle path in pixels for every tool: 6 frames, x right, y DOWN in the image
U = [300.0, 302.0, 306.0, 312.0, 318.0, 320.0]
V = [200.0, 196.0, 188.0, 180.0, 176.0, 175.0]
PX = 0.001  # m per pixel


def _expect_path(traj, fps=30.0):
    assert traj.n == 6
    np.testing.assert_allclose(traj.t, np.arange(6) / fps, atol=1e-12)
    np.testing.assert_allclose(traj.x, (np.array(U) - U[0]) * PX, atol=1e-12)
    # image y went DOWN by 25 px: the ankle went UP by 25 mm
    np.testing.assert_allclose(traj.z, -(np.array(V) - V[0]) * PX, atol=1e-12)


def _dlc(tmp_path, likelihood=(0.99,) * 6, multi=False):
    scorer = "DLC_resnet50_kicksJan1shuffle1_100000"
    lines = [",".join(["scorer"] + [scorer] * 6)]
    if multi:
        lines.append(",".join(["individuals"] + ["infant1"] * 6))
    lines.append("bodyparts,knee,knee,knee,ankle,ankle,ankle")
    lines.append("coords,x,y,likelihood,x,y,likelihood")
    for k in range(6):
        lines.append(f"{k},{U[k] - 40:.3f},{V[k] - 60:.3f},0.95,{U[k]:.3f},{V[k]:.3f},{likelihood[k]}")
    p = tmp_path / "kick_DLC.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_dlc_three_header_rows_picks_the_ankle_and_flips_y(tmp_path):
    traj = import_file(str(_dlc(tmp_path)), "dlc", fps=30, m_per_px=PX)
    _expect_path(traj)
    assert traj.metadata["point"] == "ankle" and traj.source == "dlc"


def test_dlc_multi_animal_names_individual_and_bodypart(tmp_path):
    traj = import_file(str(_dlc(tmp_path, multi=True)), "dlc", fps=30, m_per_px=PX)
    assert traj.metadata["point"] == "infant1/ankle"
    _expect_path(traj)


def test_dlc_low_likelihood_frame_is_bridged_linearly(tmp_path):
    lik = (0.99, 0.99, 0.2, 0.99, 0.99, 0.99)
    traj = import_file(str(_dlc(tmp_path, lik)), "dlc", fps=30, m_per_px=PX)
    assert traj.metadata["bridged_frames"] == "1"
    assert traj.x[2] == pytest.approx((U[1] + U[3]) / 2 * PX - U[0] * PX)  # interpolated, not the tracked 306


def test_dlc_low_likelihood_refused_names_file_line_and_frame(tmp_path):
    lik = (0.99, 0.99, 0.2, 0.99, 0.99, 0.99)
    src = _dlc(tmp_path, lik)
    with pytest.raises(InputError) as exc:
        import_file(str(src), "dlc", fps=30, m_per_px=PX, low_confidence="refuse")
    assert f"{src}:6: frame 2" in str(exc.value) and "0.200 < --min-confidence 0.6" in str(exc.value)


def test_low_confidence_ends_are_trimmed_not_extrapolated(tmp_path):
    lik = (0.1, 0.99, 0.99, 0.99, 0.99, 0.3)
    traj = import_file(str(_dlc(tmp_path, lik)), "dlc", fps=30, m_per_px=PX)
    assert traj.n == 4 and traj.metadata["trimmed_frames"] == "2" and traj.metadata["first_frame"] == "1"
    assert traj.t[0] == 0.0 and traj.x[0] == 0.0


def test_gap_longer_than_half_a_second_is_refused(tmp_path):
    p = tmp_path / "gap.csv"
    rows = ["frame,x,y", "0,300,200", "1,301,199"] + [f"{k},," for k in range(2, 20)] + ["20,310,190", "21,311,189"]
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"gap of 18 frames \(0.60 s\)"):
        import_file(str(p), "pixels", fps=30, m_per_px=PX)


def test_kinovea_csv_export_with_quoted_cells(tmp_path):
    p = tmp_path / "kinovea.csv"
    lines = ['"Time","Knee/0/X","Knee/0/Y","Right ankle/0/X","Right ankle/0/Y"']
    for k in range(6):
        lines.append(f'"{k / 30:.4f}","{U[k] - 40}","{V[k] - 60}","{U[k]}","{V[k]}"')
    p.write_text("\n".join(lines) + "\n")
    traj = import_file(str(p), "kinovea", fps=30, m_per_px=PX)
    assert traj.metadata["point"] == "Right ankle"
    _expect_path(traj)


def test_kinovea_semicolon_and_decimal_comma_with_time_in_ms(tmp_path):
    p = tmp_path / "kinovea_fr.csv"
    def fr(value: float) -> str:  # a French locale: decimal comma
        return f'"{value:.1f}"'.replace(".", ",")

    lines = ['"Time";"Trajectory 1/0/X";"Trajectory 1/0/Y"']
    lines += [f"{fr(k * 1000 / 30)};{fr(U[k])};{fr(V[k])}" for k in range(6)]
    p.write_text("\n".join(lines) + "\n")
    traj = import_file(str(p), "kinovea", fps=30, m_per_px=PX)
    _expect_path(traj)


def test_tracker_export_is_world_units_y_up_and_uses_its_t_column(tmp_path):
    p = tmp_path / "tracker.txt"
    # Tracker: calibrated in metres, y already up, t in s; two tracks side by side
    lines = ["ankle\t\t\tknee\t\t", "t\tx\ty\tt\tx\ty"]
    for k in range(6):
        lines.append(f"{k / 30:.6E}\t{U[k] * PX:.6E}\t{-V[k] * PX:.6E}\t{k / 30:.6E}\t0.1\t0.2")
    p.write_text("\n".join(lines) + "\n")
    traj = import_file(str(p), "tracker", fps=30, m_per_px=1.0)
    _expect_path(traj)
    assert traj.metadata["unit"] == "tracker unit" and "m_per_px" not in traj.metadata


def test_tracker_refuses_t_off_the_frame_grid_of_fps(tmp_path):
    p = tmp_path / "tracker.csv"
    p.write_text("mass A\nt,x,y\n0,0,0\n0.05,0.001,0.002\n0.1,0.002,0.003\n")
    with pytest.raises(InputError, match=r"tracker.csv:4: mass A.t: 0.05 s is not on a frame of --fps 30"):
        import_file(str(p), "tracker", fps=30, m_per_px=1.0)


def _openpose(tmp_path, conf=(0.9,) * 6, empty_frame=None):
    d = tmp_path / "openpose_json"
    d.mkdir()
    for k in range(6):
        kp = [0.0] * 75
        kp[11 * 3 : 11 * 3 + 3] = [U[k], V[k], conf[k]]  # RAnkle
        kp[14 * 3 : 14 * 3 + 3] = [U[k] + 20, V[k], 0.8]  # LAnkle
        people = [] if k == empty_frame else [{"person_id": [-1], "pose_keypoints_2d": kp, "face_keypoints_2d": []}]
        (d / f"kick_{k:012d}_keypoints.json").write_text(json.dumps({"version": 1.3, "people": people}))
    return d


def test_openpose_folder_body25_right_ankle(tmp_path):
    traj = import_file(str(_openpose(tmp_path)), "openpose", point="RAnkle", fps=30, m_per_px=PX)
    _expect_path(traj)


def test_openpose_default_point_is_ambiguous_between_two_ankles(tmp_path):
    with pytest.raises(InputError, match="several ankle points, choose one with --point: RAnkle, LAnkle"):
        import_file(str(_openpose(tmp_path)), "openpose", fps=30, m_per_px=PX)


def test_openpose_frame_without_people_is_bridged(tmp_path):
    traj = import_file(str(_openpose(tmp_path, empty_frame=3)), "openpose", point="RAnkle", fps=30, m_per_px=PX)
    assert traj.metadata["bridged_frames"] == "1" and traj.n == 6


def test_openpose_truncated_keypoints_names_the_file_and_field(tmp_path):
    d = _openpose(tmp_path)
    bad = d / "kick_000000000002_keypoints.json"
    bad.write_text(json.dumps({"people": [{"pose_keypoints_2d": [1.0, 2.0, 0.5]}]}))
    with pytest.raises(InputError, match=r"kick_000000000002_keypoints.json: people\[0\].pose_keypoints_2d: 3 values, BODY_25 has 75"):
        import_file(str(d), "openpose", point="RAnkle", fps=30, m_per_px=PX)


def test_pixels_calibration_by_known_length_equals_scale(tmp_path):
    p = tmp_path / "px.csv"
    p.write_text("frame,x,y\n" + "".join(f"{k + 100},{U[k]},{V[k]}\n" for k in range(6)))
    a = import_file(str(p), "pixels", fps=30, m_per_px=PX)
    b = import_file(str(p), "pixels", fps=30, calib_px=250.0, calib_m=0.25)  # a 25 cm ruler spans 250 px
    _expect_path(a)
    np.testing.assert_allclose(a.x, b.x, atol=1e-15)
    np.testing.assert_allclose(a.z, b.z, atol=1e-15)
    assert a.metadata["first_frame"] == "100"


def test_cli_import_writes_a_readable_trajectory_csv(tmp_path, capsys):
    src = _dlc(tmp_path)
    out = tmp_path / "out" / "kick.csv"
    rc = main(["trajectories", "import", str(src), "--format", "dlc", "--fps", "29.97", "--calib-px", "100", "--calib-m", "0.1", "-o", str(out)])
    assert rc == 0, capsys.readouterr().err
    traj = read_csv(out)
    assert traj.fps == 29.97 and traj.source == "dlc" and traj.metadata["point"] == "ankle"
    assert traj.z[-1] == pytest.approx(0.025)
    assert "imported" in capsys.readouterr().out


@pytest.mark.parametrize(
    "fmt,content,needle",
    [
        ("dlc", "bodyparts,ankle,ankle\ncoords,x,y\n0,1,2\n", "kick.txt:1: missing the DeepLabCut header row 'scorer'"),
        ("dlc", "scorer,s,s\nbodyparts,ankle,ankle\ncoords,x,y\n0,1,abc\n", "kick.txt:4: ankle.y: 'abc' is not a number"),
        ("dlc", "scorer,s,s\nbodyparts,ankle,ankle\ncoords,x,y\n0,1\n", "kick.txt:4: expected 3 columns like the header, got 2"),
        ("kinovea", '"Frame","A/0/X"\n', 'kick.txt:1: expected a Kinovea header starting with "Time"'),
        ("kinovea", '"Time","A/0/X","A/0/Y"\n"0","1","2"\n"0","1","2"\n', "kick.txt:3: Time 0 does not follow 0"),
        ("tracker", "mass A\nx\ty\n1\t2\n", "kick.txt:1: no Tracker column header with a 't' column"),
        ("pixels", "frame,x\n0,1\n", "kick.txt:1: header must be 'frame,x,y'"),
        ("pixels", "frame,x,y\n0,1,2\n0,1,2\n", "kick.txt:3: frame 0 does not follow frame 0"),
        ("pixels", "frame,x,y\n0,1,inf\n1,2,3\n", "kick.txt:2: y: non-finite value 'inf'"),
        ("pixels", "", "kick.txt:1: empty file"),
    ],
)
def test_malformed_tool_file_is_one_error_line_exit_2(tmp_path, capsys, fmt, content, needle):
    src = tmp_path / "kick.txt"
    src.write_text(content)
    rc = main(["trajectories", "import", str(src), "--format", fmt, "--fps", "30", "--m-per-px", "0.001", "-o", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and needle in err, err
    assert not (tmp_path / "o.csv").exists()


def test_binary_garbage_is_refused_by_importers(tmp_path, capsys):
    src = tmp_path / "video.mp4"
    src.write_bytes(b"\x00\x00\x00\x18ftypmp42\x00\x00\x00\x00")
    rc = main(["trajectories", "import", str(src), "--format", "dlc", "--fps", "30", "--m-per-px", "0.001", "-o", str(tmp_path / "o.csv")])
    err = capsys.readouterr().err
    assert rc == 2 and f"error: {src}:1: binary data (NUL byte); not a DeepLabCut CSV" in err


@pytest.mark.parametrize(
    "extra,needle",
    [
        ([], "--m-per-px: a scale is required"),
        (["--calib-px", "100"], "--calib-m: --calib-px and --calib-m go together"),
        (["--m-per-px", "0.001", "--calib-px", "100", "--calib-m", "0.1"], "not both"),
        (["--m-per-px", "-1"], "--m-per-px: must be a positive number"),
        (["--m-per-px", "0.001", "--min-confidence", "2"], "--min-confidence: must be within 0..1"),
    ],
)
def test_bad_scale_options_exit_2(tmp_path, capsys, extra, needle):
    src = _dlc(tmp_path)
    rc = main(["trajectories", "import", str(src), "--format", "dlc", "--fps", "30", "-o", str(tmp_path / "o.csv")] + extra)
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.count("\n") == 1, err


def _dlc3d(tmp_path, traj, depth_mm):
    """DeepLabCut 3D's triangulated CSV: camera 1's frame (x right, y DOWN, z away), millimetres, no likelihood."""
    scorer = "DLC_3D"
    lines = [",".join(["scorer"] + [scorer] * 6), "bodyparts,knee,knee,knee,ankle,ankle,ankle",
             "coords,x,y,z,x,y,z"]
    for k in range(traj.n):
        x, y, z = 20.0 + traj.x[k] * 1000, -35.0 - traj.z[k] * 1000, 640.0 + depth_mm[k]
        cell = "" if k == 5 else f"{x:.4f}"  # one frame the triangulation lost
        lines.append(f"{k},{x + 30:.4f},{y - 90:.4f},{z:.4f},{cell},{y:.4f},{z:.4f}")
    p = tmp_path / "kick_DLC_3D.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def test_a_deeplabcut_3d_file_gives_its_image_plane_up_and_measures_the_depth(tmp_path):
    from trajectories import load_trajectory

    traj = load_trajectory("S3-T3")
    depth = 9.0 * np.sin(np.linspace(0.0, 6.0, traj.n))  # the foot moves toward and away from the camera
    src = _dlc3d(tmp_path, traj, depth)
    got = import_file(str(src), "dlc", fps=traj.fps, m_per_px=0.001)  # units: mm
    assert got.metadata["point"] == "ankle" and int(got.metadata["bridged_frames"]) == 1
    keep = np.arange(traj.n) != 5
    np.testing.assert_allclose(got.x[keep], traj.x[keep], atol=1e-6)
    np.testing.assert_allclose(got.z[keep], traj.z[keep], atol=1e-6)  # camera y down -> up
    assert got.metadata["off_plane_axis"] == "z"
    assert float(got.metadata["off_plane_range_m"]) == pytest.approx(np.ptp(depth) / 1000, abs=1e-4)
    side = import_file(str(src), "dlc", fps=traj.fps, m_per_px=0.001, axes="z,-y")  # a camera beside the plane
    np.testing.assert_allclose(side.x, (depth - depth[0]) / 1000, atol=1e-6)
    with pytest.raises(InputError, match="--axes: .*is 2D"):
        import_file(str(_dlc(tmp_path)), "dlc", fps=30, m_per_px=PX, axes="x,-y")
