"""Only regular files are read, with a size cap (issue 14, item 6 of "What broke").

Before: a FIFO as trajectory, profile or signing key hung `hil` forever; /dev/zero exhausted
memory; a 200 MB CSV took 286 s and 7.4 GB to pass `check`.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from hil.cli import main
from trajectories.csvio import MAGIC, parse_csv_text, read_csv
from trajectories.files import MAX_TRAJECTORY_BYTES

pytestmark = [pytest.mark.unit, pytest.mark.timeout(60)]


@pytest.mark.parametrize("argv", [
    lambda f: ["check", f],
    lambda f: ["check", "S2-T4", "--profile", f],
    lambda f: ["emulate", "--signing-key", f, "--duration", "0.1"],
    lambda f: ["trajectories", "import", f, "--format", "pixels", "--fps", "30", "--m-per-px", "0.001", "-o", f + ".csv"],
], ids=["trajectory", "profile", "signing-key", "import"])
@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "/dev/null"])
def test_a_fifo_or_device_is_refused_with_exit_2_at_once(request, capsys, argv, special):
    path = request.getfixturevalue("fifo") if special == "fifo" else special
    start = time.monotonic()
    assert main(argv(path)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "only regular files are read" in err, err
    assert time.monotonic() - start < 10.0


def test_a_200_mb_csv_is_refused_by_size_in_a_moment(tmp_path, capsys):
    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:
        fh.write(f"{MAGIC}\nt,x,z\n".encode())
        fh.truncate(200 * 1024 * 1024)  # a sparse 200 MB file: the cap is checked before a byte is read
    start = time.monotonic()
    assert main(["check", str(big)]) == 2
    assert time.monotonic() - start < 5.0
    err = capsys.readouterr().err
    assert "200.0 MiB is larger than the 2 MiB accepted" in err


def test_the_fast_reader_gives_exactly_the_per_line_values(tmp_path):
    rng = np.random.default_rng(3)
    n = 50_000  # ~1.7 MB, under the cap
    t = np.cumsum(rng.uniform(0.001, 0.05, n))
    x, z = rng.normal(0, 0.05, n), rng.normal(0, 0.05, n)
    rows = [f"{a:.9f},{b:.7e},{c:+.6f}" for a, b, c in zip(t, x, z)]
    rows[7] = " " + rows[7].replace(",", " , ") + " \r"  # blanks and a CR: still the fast path's characters
    text = f"{MAGIC}\nt,x,z\n" + "\n".join(rows) + "\n"
    path = tmp_path / "f.csv"
    path.write_text(text)
    assert path.stat().st_size < MAX_TRAJECTORY_BYTES
    fast = read_csv(path)
    expect = np.array([[float(c) for c in r.split(",")] for r in rows])
    assert np.array_equal(np.column_stack([fast.t, fast.x, fast.z]), expect)


@pytest.mark.parametrize("row, message", [
    ("0.2,1_0,0", ":5: column x: '1_0' is not a number"),
    ("0.2,nan,0", ":5: column x: non-finite value 'nan'"),
    ("0.2,1e999,0", ":5: column x: non-finite value '1e999'"),
    ("0.1,0,0", ":5: t=0.1 is not after the previous t=0.1; t must strictly increase"),
    ("0.2,0", ":5: expected 3 columns (t,x,z), got 2"),
    ("", ":5: empty line inside the data rows"),
])
def test_per_line_errors_survive_the_fast_reader(row, message):
    text = f"{MAGIC}\nt,x,z\n0,0,0\n0.1,0,0\n{row}\n0.3,0,0\n"
    with pytest.raises(Exception) as info:
        parse_csv_text(text, "f.csv")
    assert str(info.value) == "f.csv" + message
