"""Issue 21, item 9: GAINS.toml, CORRECTION.csv and a run directory's files are refused by their size before a byte
of them is read, through the one guarded reader (`trajectories.files.read_input_file`).

Each file just over its cap, and a sparse one of 8 GiB (what /dev/zero would be as a regular file), is one
`error:` line naming it, exit 2 (docs/CONTRACT.md, "Exit codes"), in a moment and without reading it; a
valid file at exactly the cap is read whole. The spy below counts the bytes the guarded reader took from
each path it opened.
"""

from __future__ import annotations

import json
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.inputs.correction import MAGIC, MAX_CORRECTION_BYTES, read_correction
from hil.inputs.gains import load_gains
from trajectories import load_trajectory
from trajectories.errors import InputError
from trajectories.files import MAX_RUN_FILE_BYTES, MAX_SMALL_FILE_BYTES, MIB

pytestmark = pytest.mark.timeout(60)
TRIAL = "S2-T4"
HUGE = 8 << 30  # bytes: a sparse 8 GiB file; reading it would take seconds and 8 GiB of memory
CAPS = {"--gains": (MAX_SMALL_FILE_BYTES, "gains file (GAINS.toml)"),
        "--correction": (MAX_CORRECTION_BYTES, "correction file")}


class ReadSpy:
    """Counts the bytes ``os.read`` returns per path opened with ``os.open`` (the guarded reader's calls)."""

    def __init__(self, monkeypatch) -> None:
        self.opened: dict[int, str] = {}
        self.read: dict[str, int] = {}
        real_open, real_read = os.open, os.read

        def spy_open(path, flags, *args, **kwargs):
            fd = real_open(path, flags, *args, **kwargs)
            self.opened[fd] = os.fspath(path)
            self.read.setdefault(os.fspath(path), 0)
            return fd

        def spy_read(fd, n):
            data = real_read(fd, n)
            if fd in self.opened:
                self.read[self.opened[fd]] += len(data)
            return data

        monkeypatch.setattr(os, "open", spy_open)
        monkeypatch.setattr(os, "read", spy_read)


def _sparse(path: Path, size: int, head: bytes = b"") -> Path:
    """Write ``head`` to ``path`` and extend it, sparse, to ``size`` bytes (no block of the rest is written)."""
    with open(path, "wb") as fh:
        fh.write(head)
        fh.truncate(size)
    return path


def _padded(path: Path, size: int, before: str, after: str) -> Path:
    """Write ``before``, a comment line, then ``after`` to ``path``: ``size`` bytes exactly."""
    pad = size - len(before) - len(after) - len("# \n")
    assert pad >= 0
    path.write_text(before + "# " + "x" * pad + "\n" + after)
    assert path.stat().st_size == size
    return path


def _gains(path: Path, size: int) -> Path:
    """A valid GAINS.toml of exactly ``size`` bytes: a long header comment, then one pid gain."""
    return _padded(path, size, "", '[pid]\n"posCtlPid.zKp" = 2.5\n')


def _correction(path: Path, size: int, controller: str = "pid") -> Path:
    """A valid CORRECTION.csv for TRIAL of exactly ``size`` bytes (a long comment line among the header's)."""
    traj = load_trajectory(TRIAL)
    t = np.asarray(traj.t) - float(traj.t[0])
    rows = "".join(f"{v:.6f},0.01,0.0,-0.01\n" for v in t)
    return _padded(path, size, f"{MAGIC}\n# trajectory: {TRIAL}\n# controller: {controller}\n", "t,dx,dy,dz\n" + rows)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err


def _simulate(tmp_path: Path, *opts: str, controller: str = "pid") -> list[str]:
    return ["simulate", TRIAL, "--controller", controller, *opts, "--out", str(tmp_path / "run")]


def _traced(argv: list[str]) -> tuple[int, int]:
    """Run ``main(argv)``; return its exit code and the peak of traced allocations (bytes).

    No wall-clock bound: the bytes read (0) and the allocations say the file was not read, on a busy machine too.
    """
    tracemalloc.start()
    try:
        code = main(argv)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return code, peak


@pytest.mark.unit
@pytest.mark.parametrize("size", ["cap+1", "8GiB"])
@pytest.mark.parametrize("option", ["--gains", "--correction"])
def test_simulate_refuses_a_gains_or_correction_file_over_its_cap_without_reading_it(tmp_path, capsys, monkeypatch,
                                                                                     option, size):
    cap, what = CAPS[option]
    big = _sparse(tmp_path / ("GAINS.toml" if option == "--gains" else "CORRECTION.csv"),
                  cap + 1 if size == "cap+1" else HUGE, b"# a file too large\n")
    assert main(_simulate(tmp_path, option, str(tmp_path / "absent"))) == 2  # imports the command's modules
    assert "no such file" in _one_error_line(capsys)
    spy = ReadSpy(monkeypatch)
    code, peak = _traced(_simulate(tmp_path, option, str(big)))
    assert code == 2
    err = _one_error_line(capsys)
    # one byte over: said in bytes ("1.0 MiB is larger than the 1 MiB accepted" said nothing)
    why = f"{cap + 1} bytes is larger than the {cap} bytes ({cap / MIB:g} MiB) accepted" if size == "cap+1" \
        else f"{HUGE / MIB:.1f} MiB is larger than the {cap / MIB:g} MiB accepted"
    assert err == f"error: {big}: {what}: {why}\n", err
    assert spy.read.get(str(big)) == 0, spy.read  # opened by the guarded reader, not one byte read
    assert peak < MIB, peak
    assert not (tmp_path / "run").exists()


@pytest.mark.unit
def test_a_gains_file_and_a_correction_at_their_caps_are_read_whole_and_one_byte_more_is_refused(tmp_path):
    gains = load_gains(_gains(tmp_path / "GAINS.toml", MAX_SMALL_FILE_BYTES))
    assert gains is not None and gains.model_gains("pid") == {"CF_PID_Z_KP": 2.5}
    c = read_correction(_correction(tmp_path / "CORRECTION.csv", MAX_CORRECTION_BYTES))
    assert c.controller == "pid" and c.delta.shape == (len(load_trajectory(TRIAL).t), 3)
    for path, read in ((_gains(tmp_path / "g1.toml", MAX_SMALL_FILE_BYTES + 1), load_gains),
                       (_correction(tmp_path / "c1.csv", MAX_CORRECTION_BYTES + 1), read_correction)):
        with pytest.raises(InputError, match="bytes is larger than the") as exc:
            read(path)
        assert str(exc.value).startswith(f"{path}: ")


@pytest.mark.unit
def test_simulate_takes_a_gains_file_and_a_correction_at_their_caps(tmp_path, capsys, monkeypatch):
    # the commands go past each file at its cap: the gains to the correction (refused by its size), the
    # correction to the check that it was learned for the controller flown (refused: pid's, flying mellinger)
    gains = _gains(tmp_path / "GAINS.toml", MAX_SMALL_FILE_BYTES)
    at_cap = _correction(tmp_path / "CORRECTION.csv", MAX_CORRECTION_BYTES)
    over = _sparse(tmp_path / "big.csv", HUGE)
    spy = ReadSpy(monkeypatch)
    assert main(_simulate(tmp_path, "--gains", str(gains), "--correction", str(over))) == 2
    assert _one_error_line(capsys).startswith(f"error: {over}: correction file: ")
    assert main(_simulate(tmp_path, "--correction", str(at_cap), controller="mellinger")) == 2
    assert f"{at_cap}: learned for controller 'pid', not 'mellinger'" in _one_error_line(capsys)
    assert spy.read == {str(gains): MAX_SMALL_FILE_BYTES, str(over): 0, str(at_cap): MAX_CORRECTION_BYTES}, spy.read


def _run_dir(tmp_path: Path, name: str, kind: str) -> tuple[Path, Path]:
    """A run directory of TRIAL (mellinger) whose ``name`` is ``kind``: a sparse 8 GiB file, a link to /dev/zero or
    missing; the other of flight.csv and metrics.json valid. Return the directory and the bad file."""
    run = tmp_path / f"run-{kind}"
    run.mkdir()
    (run / "flight.csv").write_text("t,ref_x,ref_y,ref_z,x,y,z\n0,0,0,1,0,0,1\n0.1,0,0,1,0,0,1\n")
    (run / "metrics.json").write_text(json.dumps({"trajectory": TRIAL, "controller": "mellinger"}))
    bad = run / name
    bad.unlink()
    if kind == "sparse":
        _sparse(bad, HUGE, b"{" if name.endswith(".json") else b"t,ref_x,ref_y,ref_z,x,y,z\n")
    elif kind == "dev-zero-link":
        bad.symlink_to("/dev/zero")
    return run, bad


def _refused(capsys, monkeypatch, argv: list[str], bad: Path, kind: str, trace: bool) -> None:
    """Run ``argv``: exit 2, one error line naming ``bad``, none of it read."""
    spy = ReadSpy(monkeypatch)
    if trace:
        code, peak = _traced(argv)
        assert peak < 9 * MIB, peak  # the reader's 8 MiB read buffer for the small flight.csv, not the file
    else:
        code = main(argv)
    assert code == 2
    err = _one_error_line(capsys)
    why = f"{HUGE / MIB:.1f} MiB is larger than the {MAX_RUN_FILE_BYTES / MIB:g} MiB accepted" if kind == "sparse" \
        else "is a character device; only regular files are read"
    assert err.startswith(f"error: {bad}: ") and why in err, err
    assert spy.read.get(str(bad)) == 0, spy.read


@pytest.mark.unit
@pytest.mark.parametrize("kind", ["sparse", "dev-zero-link"])
@pytest.mark.parametrize("name", ["flight.csv", "metrics.json"])
def test_report_refuses_a_run_directory_file_like_dev_zero_at_once(tmp_path, capsys, monkeypatch, name, kind):
    run, bad = _run_dir(tmp_path, name, kind)
    same, _ = _run_dir(tmp_path, name, "missing")
    assert main(["report", str(same)]) == 2  # the same path to the file, which is missing: imports what it needs
    assert "missing (the run did not finish)" in _one_error_line(capsys) or name == "flight.csv"
    _refused(capsys, monkeypatch, ["report", str(run)], bad, kind, trace=True)
    assert not (run / "report.md").exists()


@pytest.mark.sim  # learn --runs builds the feedforward plan (the emulator's chirp) before it reads the runs
@pytest.mark.parametrize("kind", ["sparse", "dev-zero-link"])
@pytest.mark.parametrize("name", ["flight.csv", "metrics.json"])
def test_learn_refuses_a_run_directory_file_like_dev_zero(tmp_path, capsys, monkeypatch, name, kind):
    run, bad = _run_dir(tmp_path, name, kind)
    out = tmp_path / "CORRECTION.csv"
    resource = pytest.importorskip("resource")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB: the process's high-water mark
    _refused(capsys, monkeypatch, ["learn", TRIAL, "--controller", "mellinger", "--runs", str(run), "-o", str(out)],
             bad, kind, trace=False)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss < 256 * 1024  # KiB: no 8 GiB read
    assert not out.exists()
