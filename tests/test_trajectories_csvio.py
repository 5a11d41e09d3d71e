"""CSV v1: round trip, and every malformed file refused with one `error: FILE:LINE: ...` line and exit 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hil.cli import main
from trajectories import Trajectory, load_trajectory
from trajectories.csvio import MAGIC, format_csv, read_csv, write_csv
from trajectories.errors import InputError

GOOD_HEAD = f"{MAGIC}\n# id: S2-T4\n# fps: 29.97\n# source: synthetic\nt,x,z\n"


@pytest.mark.unit
def test_round_trip_keeps_values_fps_and_unknown_metadata(tmp_path):
    fps = 29.97
    t = np.arange(500) / fps
    traj = Trajectory(t=t, x=0.05 * np.sin(t), z=-0.03 * np.cos(3 * t), fps=fps, id="kick-1", source="dlc",
                      metadata={"point": "ankle", "operator": "lab A: camera 2"})
    path = tmp_path / "kick.csv"
    write_csv(traj, path)
    back = read_csv(path)
    assert back.fps == 29.97 and back.id == "kick-1" and back.source == "dlc"
    assert dict(back.metadata) == {"point": "ankle", "operator": "lab A: camera 2"}
    np.testing.assert_allclose(back.t, t, atol=5e-7)
    np.testing.assert_allclose(back.x, traj.x, atol=5e-7)
    np.testing.assert_allclose(back.z, traj.z, atol=5e-7)
    assert format_csv(back) == path.read_text()  # a second round trip is byte-identical


@pytest.mark.unit
def test_written_header_matches_the_contract_sample(tmp_path):
    traj = Trajectory(t=[0.0, 1 / 29.97], x=[0.0, 0.000412], z=[0.0, -0.00015], fps=29.97, id="S2-T4", source="synthetic")
    assert format_csv(traj) == GOOD_HEAD + "0.000000,0.000000,0.000000\n0.033367,0.000412,-0.000150\n"


@pytest.mark.unit
def test_time_keeps_strictly_increasing_at_the_fastest_rate(tmp_path):
    fps = 10_000.0  # the fastest rate trajectories.bounds allows
    traj = Trajectory(t=np.arange(5) / fps, x=np.zeros(5), z=np.zeros(5), fps=fps, id="fast", source="test")
    write_csv(traj, tmp_path / "fast.csv")
    assert np.all(np.diff(read_csv(tmp_path / "fast.csv").t) > 0)


@pytest.mark.unit
def test_writer_refuses_samples_closer_than_the_bound(tmp_path):
    fps = 3_000_000.0  # no camera films a kick at 3 MHz: a unit mistake, refused like the reader does
    traj = Trajectory(t=np.arange(5) / fps, x=np.zeros(5), z=np.zeros(5), fps=fps, id="fast", source="test")
    with pytest.raises(InputError, match="at least 0.0001 s apart"):
        write_csv(traj, tmp_path / "fast.csv")


@pytest.mark.unit
def test_hand_written_file_without_metadata_gets_fps_from_time(tmp_path):
    p = tmp_path / "hand.csv"
    p.write_text(f"{MAGIC}\nt,x,z\n0,0,0\n0.04,0.001,0\n0.08,0.002,0\n")
    traj = load_trajectory(str(p))
    assert traj.fps == pytest.approx(25.0) and traj.id == "hand" and traj.source == "file"


@pytest.mark.unit
def test_writer_is_atomic_and_leaves_no_temp_file(tmp_path):
    traj = Trajectory(t=[0.0, 0.1], x=[0.0, 0.0], z=[0.0, 0.0], fps=10, id="a", source="test")
    write_csv(traj, tmp_path / "a.csv")
    bad = Trajectory(t=[0.0, 0.1], x=[0.0, float("nan")], z=[0.0, 0.0], fps=10, id="a", source="test")
    with pytest.raises(InputError):
        write_csv(bad, tmp_path / "a.csv")
    assert [p.name for p in tmp_path.iterdir()] == ["a.csv"]
    assert read_csv(tmp_path / "a.csv").n == 2  # the good file survived


MALFORMED = [
    ("empty", b"", 1, "empty file"),
    ("header_only", (GOOD_HEAD).encode(), 5, "no data rows"),
    ("one_row", (GOOD_HEAD + "0,0,0\n").encode(), 6, "only 1 data row"),
    ("nan", (GOOD_HEAD + "0,0,0\n0.03,nan,0\n").encode(), 7, "column x: non-finite value 'nan'"),
    ("inf", (GOOD_HEAD + "0,0,0\n0.03,0,-inf\n").encode(), 7, "column z: non-finite value '-inf'"),
    ("t_not_increasing", (GOOD_HEAD + "0,0,0\n0.03,0,0\n0.03,0,0\n").encode(), 8, "t=0.03 is not after the previous t=0.03"),
    ("t_decreasing", (GOOD_HEAD + "0.1,0,0\n0.03,0,0\n").encode(), 7, "t must strictly increase"),
    ("missing_column", (GOOD_HEAD + "0,0,0\n0.03,0\n").encode(), 7, "expected 3 columns (t,x,z), got 2"),
    ("extra_column", (GOOD_HEAD + "0,0,0,0\n0.03,0,0\n").encode(), 6, "expected 3 columns (t,x,z), got 4"),
    ("header_missing_column", (f"{MAGIC}\nt,x\n0,0\n0.1,0\n").encode(), 2, "header must be 't,x,z'"),
    ("non_numeric", (GOOD_HEAD + "0,0,0\n0.03,abc,0\n").encode(), 7, "column x: 'abc' is not a number"),
    ("empty_cell", (GOOD_HEAD + "0,0,0\n0.03,,0\n").encode(), 7, "column x: '(empty)' is not a number"),
    ("binary_nul", b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", 3, "binary data (NUL byte)"),
    ("non_utf8", (GOOD_HEAD + "0,0,0\n").encode() + b"0.03,\xff\xfe,0\n", 7, "not UTF-8 text (byte 0xff)"),
    ("missing_magic", b"t,x,z\n0,0,0\n0.1,0,0\n", 1, "expected '# kickflight-trajectory v1' as the first line"),
    ("bad_fps", (f"{MAGIC}\n# fps: fast\nt,x,z\n0,0,0\n0.1,0,0\n").encode(), 2, "fps: 'fast' is not a positive number"),
    ("blank_line_inside", (GOOD_HEAD + "0,0,0\n\n0.1,0,0\n").encode(), 7, "empty line inside the data rows"),
]


@pytest.mark.unit
@pytest.mark.parametrize("name,content,line,what", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_is_one_error_line_naming_file_and_line_exit_2(tmp_path, capsys, name, content, line, what):
    path = tmp_path / f"{name}.csv"
    path.write_bytes(content)
    rc = main(["trajectories", "show", str(path)])
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.startswith(f"error: {path}:{line}: ") and what in err, err
    assert err.count("\n") == 1 and out == ""


@pytest.mark.integration
def test_malformed_file_via_the_installed_command_exits_2_without_traceback(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text(GOOD_HEAD + "0,0,0\n0.03,1e400,0\n")
    proc = subprocess.run([sys.executable, "-m", "hil", "trajectories", "show", str(path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == f"error: {path}:7: column x: non-finite value '1e400'\n"


@pytest.mark.unit
def test_unknown_trial_id_names_it_and_lists_ids(capsys):
    rc = main(["trajectories", "show", "S11-T1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: S11-T1: not a bundled trial id") and "S1-T1" in err


@pytest.mark.unit
def test_windows_line_endings_and_a_utf8_bom_are_accepted(tmp_path):
    p = tmp_path / "excel.csv"
    p.write_bytes(b"\xef\xbb\xbf" + (GOOD_HEAD + "0,0,0\n0.033367,0.001,0.002\n").replace("\n", "\r\n").encode())
    traj = read_csv(p)
    assert traj.n == 2 and traj.id == "S2-T4" and traj.z[1] == 0.002
