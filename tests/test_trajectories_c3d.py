"""C3D import: files written by ezc3d (the reader's own writer), a bundled trial moved through a lab as mocap sees it.

The marker follows S2-T4 in the lab's x-z plane (mm, z up, at the trial's frame rate) with a 12 mm sway in y,
a second leg's and a knee's marker beside it, and a few frames unseen (the writer stores NaN as a negative
residual); the import must give back the trial to float precision.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.cli import main
from trajectories import load_trajectory
from trajectories.csvio import read_csv
from trajectories.errors import InputError
from trajectories.importers import import_file

pytestmark = pytest.mark.unit
ezc3d = pytest.importorskip("ezc3d")

LABELS = ["Infant1:LKNE", "Infant1:LANK", "Infant1:RANK"]
ORIGIN_MM = (812.0, -140.0, 95.0)  # where the left ankle starts in the lab
UNSEEN = (40, 41, 42, 300)  # frames (0-based) the cameras lost the left ankle


def _write(path, traj, units="mm", y_up=False, scale=1000.0):
    n = traj.n
    pts = np.zeros((4, len(LABELS), n))
    pts[3] = 1.0
    sway = 12.0 * np.sin(2 * math.pi * 0.5 * traj.t)
    x, y, z = ORIGIN_MM[0] + traj.x * 1000.0, ORIGIN_MM[1] + sway, ORIGIN_MM[2] + traj.z * 1000.0
    left = np.vstack([x, y, z]) if not y_up else np.vstack([x, z, -y])  # y-up: the vertical is the file's y
    pts[:3, 1] = left * scale / 1000.0
    pts[:3, 0] = pts[:3, 1] + 80.0 * scale / 1000.0  # the knee, above and ahead
    pts[:3, 2] = pts[:3, 1] + np.array([[0.0], [150.0], [0.0]]) * scale / 1000.0  # the other leg
    for k in UNSEEN:
        pts[:3, 1, k] = np.nan
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [traj.fps]
    c["parameters"]["POINT"]["LABELS"]["value"] = LABELS
    c.add_parameter("POINT", "UNITS", [units])
    c["data"]["points"] = pts
    c.write(str(path))
    return path


def test_a_c3d_marker_by_leg_is_the_trial_again_with_its_gaps_bridged(tmp_path):
    traj = load_trajectory("S2-T4")
    src = _write(tmp_path / "kicks.c3d", traj)
    got = import_file(str(src), "c3d", fps=None, leg="left")
    assert got.metadata["point"] == "Infant1:LANK" and got.fps == pytest.approx(traj.fps)
    assert got.n == traj.n and int(got.metadata["bridged_frames"]) == len(UNSEEN)
    seen = np.setdiff1d(np.arange(traj.n), UNSEEN)
    # float32 storage of positions in mm: ~1e-4 mm; the bridged frames are a straight line across the gap
    np.testing.assert_allclose(got.x[seen], traj.x[seen], atol=1e-6)
    np.testing.assert_allclose(got.z[seen], traj.z[seen], atol=1e-6)
    assert np.abs(got.x[list(UNSEEN)] - traj.x[list(UNSEEN)]).max() < 0.01
    assert got.metadata["off_plane_axis"] == "y"
    assert float(got.metadata["off_plane_range_m"]) == pytest.approx(0.024, abs=0.001)  # the +-12 mm sway


def test_units_axes_and_the_command_line(tmp_path, capsys):
    traj = load_trajectory("S2-T4")
    src = _write(tmp_path / "yup.c3d", traj, units="m", y_up=True, scale=1.0)  # metres, y up (Motive's default)
    out = tmp_path / "right.csv"
    assert main(["trajectories", "import", str(src), "--format", "c3d", "--point", "Infant1:LANK", "--axes", "x,y",
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "off the plane (z): the marker spans 24.0 mm" in printed
    back = read_csv(out)
    np.testing.assert_allclose(back.z[:30], traj.z[:30], atol=1e-6)  # the file's y is up
    flipped = import_file(str(src), "c3d", fps=None, point="Infant1:LANK", axes="-x,y")
    np.testing.assert_allclose(flipped.x[:30], -traj.x[:30], atol=1e-6)


@pytest.mark.parametrize("kwargs, message", [
    ({"leg": "left", "point": "Infant1:LANK"}, "--leg: give --point LABEL or --leg left|right, not both"),
    ({"point": "LANK"}, "--point 'LANK' not found (points: Infant1:LKNE, Infant1:LANK, Infant1:RANK)"),
    ({}, "several points and none named like 'ankle'"),
    ({"leg": "left", "axes": "x,x"}, "--axes 'x,x': two different lab axes"),
    ({"leg": "left", "axes": "x,q"}, "--axes 'x,q'"),
    ({"leg": "left", "m_per_px": 0.001}, "--m-per-px: not with --format c3d"),
    ({"leg": "left", "fps": 25.0}, "--fps 25: "),
])
def test_bad_c3d_options_are_one_error_naming_the_option(tmp_path, kwargs, message):
    src = _write(tmp_path / "kicks.c3d", load_trajectory("S2-T4"))
    kwargs.setdefault("fps", None)
    with pytest.raises(InputError, match=None) as err:
        import_file(str(src), "c3d", **kwargs)
    assert message in str(err.value)


def test_a_file_that_is_not_c3d_or_has_unknown_units_names_the_file(tmp_path):
    bad = tmp_path / "notes.c3d"
    bad.write_bytes(b"kick trial notes\n" * 40)
    with pytest.raises(InputError, match=r"notes\.c3d: not a C3D file"):
        import_file(str(bad), "c3d", fps=None, leg="left")
    inches = _write(tmp_path / "inches.c3d", load_trajectory("S2-T4"), units="in")
    with pytest.raises(InputError, match=r"inches\.c3d: POINT:UNITS 'in': not one of mm, cm, m"):
        import_file(str(inches), "c3d", fps=None, leg="left")
    with pytest.raises(InputError, match="--leg: only with --format c3d"):
        import_file(str(inches), "dlc", fps=30.0, leg="left", m_per_px=0.001)
