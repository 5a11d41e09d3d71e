"""Issue 21, items 1 and 9: no file lifts the vehicle out of the fence; every input file through one guarded reader.

Before: a CORRECTION.csv with dz = 3 on every row parsed cleanly and `hil fly --correction` took off
to 4.03 m through a 2.0 m ceiling; dz = 1e308 ended in an OverflowError; `hil simulate` exited 0 with
every setpoint clamped; `hil learn --runs` wrote a single 1e300 sample into a new correction; gain
bounds differed per command (simulate took 1e308, a 400-digit integer was an internal error); a FIFO
as --gains, --correction or a run directory's file hung, /dev/zero read until memory ran out.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.inputs.correction import MAX_CORRECTION_M, Correction, read_correction, write_correction
from safety.monitor import RuntimeMonitor
from safety.profile import load_profile
from trajectories import load_trajectory
from trajectories.errors import InputError

pytestmark = pytest.mark.timeout(120)
TRIAL = "S2-T4"


def _correction(path: Path, d: tuple[float, float, float], controller: str = "pid") -> Path:
    """Write a CORRECTION.csv for TRIAL with delta ``d`` (m) on every row, as a hand-edited file would be."""
    traj = load_trajectory(TRIAL)
    t = np.asarray(traj.t) - float(traj.t[0])
    path.write_text("\n".join(["# kickflight-correction v1", f"# trajectory: {TRIAL}", f"# controller: {controller}",
                               "t,dx,dy,dz", *(f"{v:.6f},{d[0]!r},{d[1]!r},{d[2]!r}" for v in t)]) + "\n")
    return path


def _low_ceiling(tmp_path: Path) -> str:
    """A lab with a 1.5 m ceiling (1.4 m minus the margin): S2-T4 flies at 0.99-1.06 m, a 0.45 m lift leaves it."""
    p = tmp_path / "low.toml"
    p.write_text("[fence]\nmin = [-1.0, -1.0, 0.2]\nmax = [1.0, 1.0, 1.5]\nmargin = 0.1\n")
    return str(p)


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    return err


@pytest.mark.integration
@pytest.mark.parametrize("dz", [3.0, -0.6, 1e308])
def test_a_correction_beyond_the_documented_bound_is_refused_at_load_naming_file_and_line(tmp_path, dz):
    path = _correction(tmp_path / "CORRECTION.csv", (0.0, 0.0, dz))
    with pytest.raises(InputError) as exc:
        read_correction(path)
    assert f"{path}: line 5: dz = {dz:g} m is beyond the {MAX_CORRECTION_M:g} m" in str(exc.value)


@pytest.mark.integration
def test_a_correction_within_the_bound_still_loads(tmp_path):
    c = read_correction(_correction(tmp_path / "c.csv", (0.01, 0.0, -MAX_CORRECTION_M)))
    assert c.delta.shape[1] == 3 and float(c.delta[:, 2].min()) == -MAX_CORRECTION_M


@pytest.mark.integration
@pytest.mark.parametrize("command", ["fly", "simulate"])
@pytest.mark.parametrize("dz", [3.0, 1e308])
def test_fly_and_simulate_refuse_a_lifting_correction_with_exit_2_before_anything_starts(tmp_path, capsys, command, dz):
    path = _correction(tmp_path / "CORRECTION.csv", (0.0, 0.0, dz))
    argv = [command, TRIAL, "--correction", str(path), "--out", str(tmp_path / "run")]
    argv += ["--vehicle", "emulated", "--speed", "5"] if command == "fly" else ["--controller", "pid"]
    start = time.monotonic()
    assert main(argv) == 2
    assert f"{path}: line 5: dz" in _one_error_line(capsys)
    assert time.monotonic() - start < 30.0 and not (tmp_path / "run" / "metrics.json").exists()


@pytest.mark.integration
def test_simulate_refuses_a_correction_that_puts_setpoints_outside_the_fence_with_exit_3(tmp_path, capsys):
    # within the per-axis bound, but under a low ceiling it moves every setpoint outside the fence minus the
    # margin: before, the guard clamped all 308 of them and simulate exited 0 with a run that flew a face
    path = _correction(tmp_path / "c.csv", (0.0, 0.0, 0.45))
    code = main(["simulate", TRIAL, "--controller", "pid", "--correction", str(path), "--profile",
                 _low_ceiling(tmp_path), "--out", str(tmp_path / "run")])
    assert code == 3
    err = _one_error_line(capsys)
    assert f"the takeoff target (setpoint 1) with the correction {path}" in err and "outside the fence" in err
    assert not (tmp_path / "run").exists()


@pytest.mark.integration
def test_fly_refuses_a_takeoff_target_outside_the_fence_before_arming(tmp_path, capsys):
    path = _correction(tmp_path / "c.csv", (0.0, 0.0, 0.45))
    start = time.monotonic()
    code = main(["fly", TRIAL, "--vehicle", "emulated", "--correction", str(path), "--profile", _low_ceiling(tmp_path),
                 "--speed", "5", "--out", str(tmp_path / "run")])
    assert code == 3
    err = _one_error_line(capsys)
    assert "the takeoff target (setpoint 1)" in err and "refused before arming" in err
    assert time.monotonic() - start < 30.0  # refused before a vehicle was started


@pytest.mark.integration
def test_the_host_monitor_watches_the_climb_through_every_face_but_the_floor():
    mon = RuntimeMonitor(load_profile(None), t0=0.0, watch_estimate=False)
    mon.climbing = True
    assert mon.update_position(0.1, (0.0, 0.0, 0.0)) is None  # on the floor, rising through the fence's lower face
    assert mon.update_position(0.2, (0.0, 0.0, 1.9)) is None
    trig = mon.update_position(5.2, (0.0, 0.0, 2.05))  # through the 2.0 m ceiling during the takeoff
    assert trig is not None and trig.kind == "fence" and trig.action == "land" and "z = 2.050 m" in trig.cause
    side = RuntimeMonitor(load_profile(None), t0=0.0, watch_estimate=False)
    side.climbing = True
    trig = side.update_position(0.3, (1.2, 0.0, 0.1))  # drifting out of the side still below the floor face
    assert trig is not None and "x = 1.200 m" in trig.cause
    level = RuntimeMonitor(load_profile(None), t0=0.0, watch_estimate=False)
    assert level.update_position(0.1, (0.0, 0.0, 0.0)) is not None  # once up, the floor face counts again


@pytest.fixture(scope="module")
def simulated_run(tmp_path_factory) -> Path:
    """One simulated run directory for the module (a feedforward simulation: seconds of CPU); tests copy it."""
    run = tmp_path_factory.mktemp("simulated") / "run"
    assert main(["simulate", TRIAL, "--controller", "mellinger", "--feedforward", "--out", str(run)]) == 0
    return run


@pytest.fixture
def run_dir(tmp_path, simulated_run) -> Path:
    """A copy of the module's simulated run directory in this test's ``tmp_path``, free to be spoiled."""
    return Path(shutil.copytree(simulated_run, tmp_path / "run"))


@pytest.mark.integration
def test_learn_from_runs_refuses_an_outlier_sample_instead_of_writing_it_into_a_correction(tmp_path, capsys, run_dir):
    run = run_dir
    lines = (run / "flight.csv").read_text().splitlines()
    cells = lines[100].split(",")
    cells[6] = "1e300"  # one measured z
    lines[100] = ",".join(cells)
    (run / "flight.csv").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    out = tmp_path / "CORRECTION.csv"
    assert main(["learn", TRIAL, "--controller", "mellinger", "--runs", str(run), "-o", str(out)]) == 2
    err = _one_error_line(capsys)
    assert f"{run / 'flight.csv'}: line 101: measured" in err and "outside the fence" in err
    assert not out.exists()


@pytest.mark.integration
def test_learn_from_runs_refuses_a_jump_no_vehicle_flies(tmp_path, capsys, run_dir):
    run = run_dir
    lines = (run / "flight.csv").read_text().splitlines()
    cells = lines[100].split(",")
    cells[4] = f"{float(cells[4]) + 0.9:.6f}"  # x 0.9 m off for one frame (33 ms): inside the fence, 27 m/s
    lines[100] = ",".join(cells)
    (run / "flight.csv").write_text("\n".join(lines) + "\n")
    capsys.readouterr()
    assert main(["learn", TRIAL, "--controller", "mellinger", "--runs", str(run), "-o", str(tmp_path / "c.csv")]) == 2
    assert f"{run / 'flight.csv'}: line 101: the measured position jumps" in _one_error_line(capsys)


@pytest.mark.integration
def test_learn_from_a_clean_run_still_writes_a_bounded_correction(tmp_path, run_dir):
    run = run_dir
    out = tmp_path / "CORRECTION.csv"
    assert main(["learn", TRIAL, "--controller", "mellinger", "--runs", str(run), "-o", str(out)]) == 0
    assert float(np.abs(read_correction(out).delta).max()) < MAX_CORRECTION_M


BAD_GAINS = [
    ('"posCtlPid.xKp" = 1e308\n"posCtlPid.yKp" = 1e308\n', "posCtlPid.xKp: 1e+308 is outside 1..4"),
    ('"posCtlPid.xKp" = 1' + "0" * 400 + "\n",
     "posCtlPid.xKp: must be a finite number of a gain's size, got an integer of 401 digits"),
    ('"posCtlPid.xKp" = 0.1\n', "posCtlPid.xKp: 0.1 is outside 1..4"),
]


@pytest.mark.parametrize("argv", [
    lambda g, d: ["simulate", TRIAL, "--controller", "pid", "--gains", g, "--out", str(d)],
    lambda g, d: ["campaign", TRIAL, "--controllers", "pid", "--gains", g, "--out", str(d), "--no-plots"],
    lambda g, d: ["emulate", "--gains", g, "--duration", "0.1"],
    lambda g, d: ["fly", TRIAL, "--vehicle", "emulated", "--gains", g, "--out", str(d)],
], ids=["simulate", "campaign", "emulate", "fly"])
@pytest.mark.integration
@pytest.mark.parametrize("body,message", BAD_GAINS, ids=["1e308", "400-digits", "below-band"])
def test_every_command_bounds_gains_alike_with_exit_2_naming_the_key(tmp_path, capsys, argv, body, message):
    g = tmp_path / "GAINS.toml"
    g.write_text("[pid]\n" + body)
    assert main(argv(str(g), tmp_path / "out")) == 2
    err = _one_error_line(capsys)
    assert f"{g}: [pid] {message}" in err, err
    assert not (tmp_path / "out" / "metrics.json").exists()


@pytest.mark.parametrize("argv", [
    lambda f, d: ["simulate", TRIAL, "--controller", "pid", "--gains", f, "--out", str(d)],
    lambda f, d: ["fly", TRIAL, "--vehicle", "emulated", "--gains", f, "--out", str(d)],
    lambda f, d: ["simulate", TRIAL, "--controller", "pid", "--correction", f, "--out", str(d)],
    lambda f, d: ["fly", TRIAL, "--vehicle", "emulated", "--correction", f, "--out", str(d)],
], ids=["simulate-gains", "fly-gains", "simulate-correction", "fly-correction"])
@pytest.mark.integration
@pytest.mark.parametrize("special", ["fifo", "/dev/zero"])
def test_a_fifo_or_device_as_gains_or_correction_is_refused_at_once(request, tmp_path, capsys, argv, special):
    path = request.getfixturevalue("fifo") if special == "fifo" else special
    start = time.monotonic()
    assert main(argv(path, tmp_path / "out")) == 2
    assert "only regular files are read" in _one_error_line(capsys)
    assert time.monotonic() - start < 20.0


@pytest.mark.parametrize("command,name", [("report", "flight.csv"), ("report", "metrics.json"),
                                          ("report", "params.json"), ("learn", "flight.csv"),
                                          ("learn", "metrics.json")])
@pytest.mark.integration
def test_a_fifo_in_a_run_directory_is_refused_by_report_and_learn(tmp_path, capsys, name, command, run_dir):
    run = run_dir
    (run / name).unlink()
    os.mkfifo(run / name)
    capsys.readouterr()
    argv = ["report", str(run)] if command == "report" else [
        "learn", TRIAL, "--controller", "mellinger", "--runs", str(run), "-o", str(tmp_path / "c.csv")]
    start = time.monotonic()
    assert main(argv) == 2
    assert f"{run / name}" in (err := _one_error_line(capsys)) and "only regular files are read" in err
    assert time.monotonic() - start < 20.0


@pytest.mark.integration
def test_a_written_correction_reads_back_bounded(tmp_path):
    traj = load_trajectory(TRIAL)
    t = np.asarray(traj.t) - float(traj.t[0])
    c = Correction(TRIAL, "pid", t, np.full((t.shape[0], 3), 0.01))
    back = read_correction(write_correction(tmp_path / "c.csv", c))
    assert np.allclose(back.delta, 0.01) and math.isclose(float(back.t[-1]), float(t[-1]), abs_tol=1e-6)


def _tight(tmp_path: Path) -> str:
    """max_deviation 10 mm: S7-T2's feasible reference stays within (7.7 mm), the guard's shaping does not (15 mm)."""
    p = tmp_path / "tight.toml"
    p.write_text("[limits]\nmax_deviation = 0.01\n")
    return str(p)


@pytest.mark.integration
def test_check_refuses_a_trial_whose_position_mode_shaping_exceeds_max_deviation(tmp_path, capsys):
    assert main(["check", "S7-T2", "--profile", _tight(tmp_path)]) == 3  # before: pass ("shaped")
    out = capsys.readouterr()
    assert "guard's causal shaping (position mode, fly's default)" in out.err and "max_deviation 0.01 m" in out.err
    assert main(["check", "S7-T2"]) == 0  # the default 20 mm: flies


@pytest.mark.integration
def test_simulates_check_note_follows_what_check_judges_not_the_runtime_guard(tmp_path, capsys):
    # feedforward: the runtime guard shapes the feedforward command a little (under 10 mm), so before no note
    # was printed, yet `hil check` refuses S7-T2 with this profile; the note now says so
    assert main(["simulate", "S7-T2", "--controller", "mellinger", "--feedforward", "--profile", _tight(tmp_path),
                 "--out", str(tmp_path / "ff")]) == 0
    said = capsys.readouterr().out
    assert "note: `hil check` refuses this trial for a flight with this profile: S7-T2: refused by the safety check: " \
           "shaping:" in said
    # and with the default profile check passes S7-T2: no such note, whatever the guard did
    assert main(["simulate", "S7-T2", "--controller", "pid", "--out", str(tmp_path / "pos")]) == 0
    assert "`hil check` refuses" not in capsys.readouterr().out


@pytest.mark.parametrize("argv,message", [
    (["campaign", TRIAL, "--executor", "dask://" + "a" * 5000 + ":8786"], "at most 253 characters"),
    (["tune", TRIAL, "--controller", "pid", "--budget", str(10**11)], "--budget: must be 1..10000"),
], ids=["dask-host-5000-chars", "tune-budget"])
@pytest.mark.integration
def test_an_absurd_executor_host_or_budget_is_exit_2(tmp_path, capsys, argv, message):
    out = ["-o", str(tmp_path / "g.toml")] if argv[0] == "tune" else ["--out", str(tmp_path / "c")]
    assert main([*argv, *out]) == 2
    assert message in _one_error_line(capsys)


@pytest.mark.integration
def test_a_short_run_of_the_file_fuzz_finds_no_internal_error_and_no_flight_outside():
    # the bench (`python -m bench fuzz --files=100000`) at a test's size: 600 files, every 10th flown
    from bench.input_fuzz import fuzz_files

    c = fuzz_files(600, 100.0, 10)
    assert c.files == 600 and c.refused > 0 and c.accepted > 0 and c.guarded > 0 and c.flights > 0
    assert c.internal == 0, c.first_internal
    assert c.guarded_outside == 0 and c.flights_outside == 0


class _ArmRecorder:
    """The part of hil.vehicle.interface.Vehicle a session touches before arming; records arm commands."""

    url = "udpin:test"
    dialect = None

    def __init__(self, here=(0.0, 0.0, 0.0)) -> None:
        self.armed_calls = 0
        self.here = here

    def status(self):
        from hil.vehicle.interface import VehicleStatus

        return VehicleStatus(heartbeats=1, autopilot=12, pos_zup=self.here, armed=self.armed_calls > 0)

    def add_listener(self, fn) -> None:
        pass

    def prepare_takeoff(self, climb_m: float) -> None:
        pass

    def arm(self, on: bool = True, force: bool = False) -> int:
        self.armed_calls += 1
        return 0


@pytest.mark.parametrize("start,here,why", [
    ((0.0, 0.0, 4.03), (0.0, 0.0, 0.0), "takeoff target .* outside the fence minus its margin: refused before"),
    ((1.5, 0.0, 1.0), (0.0, 0.0, 0.0), "takeoff target .* outside the fence minus its margin: refused before"),
    ((0.0, 0.0, 1.0), (1.3, 0.0, 0.0), "the vehicle stands at x = 1.300, y = 0.000 m, outside the fence"),
    ((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), None),
], ids=["above-ceiling", "outside-side", "vehicle-outside", "inside"])
@pytest.mark.integration
def test_the_session_refuses_a_takeoff_target_outside_the_fence_before_arming(start, here, why):
    # the session's own check, for any caller that builds a Session without `hil fly`'s preparation
    from hil.replay.plan import Plan
    from hil.session.landing import Interrupts
    from hil.session.scheduler import SessionClock
    from hil.session.session import Session
    from trajectories.errors import SafetyRefusal

    pos = np.array([start])
    plan = Plan(t=np.zeros(1), pos=pos, vel=None, acc=None, ref=pos, fps=30.0)
    vehicle = _ArmRecorder(here)
    session = Session(vehicle, SessionClock(1.0), plan, load_profile(None), writer=None, interrupts=Interrupts())
    if why is not None:
        with pytest.raises(SafetyRefusal, match=why):
            session._arm()
        assert vehicle.armed_calls == 0
    else:
        session._arm()  # the recorder's heartbeat shows it armed at once
        assert vehicle.armed_calls == 1
