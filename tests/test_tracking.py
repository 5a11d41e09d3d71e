"""Replay without lag: feasible reference, identified delay, feedforward, learning, breaches (issue 12)."""

import json

import numpy as np
import pytest

from hil.cli import main
from hil.inputs.correction import Correction, read_correction, write_correction
from safety.profile import DEFAULT_PROFILE, profile_from_mapping
from trajectories import load_trajectory
from trajectories.csvio import write_csv
from trajectories.trajectory import Trajectory


def _metrics(d):
    return json.loads((d / "metrics.json").read_text())


@pytest.mark.sim
def test_feedforward_beats_position_only_in_one_comparison(tmp_path):
    pos, ff = tmp_path / "pos", tmp_path / "ff"
    assert main(["simulate", "S9-T2", "--controller", "mellinger", "--out", str(pos)]) == 0
    assert main(["simulate", "S9-T2", "--controller", "mellinger", "--feedforward", "--out", str(ff)]) == 0
    mp, mf = _metrics(pos), _metrics(ff)
    assert mf["mode"] == "feedforward"
    for a in ("x", "z"):
        assert mf["mse"][a] < mp["mse"][a] / 2  # measured 4x (z) to 40x (x); must never be worse
        assert abs(mf["lag_s"][a]) < 0.05 < mp["lag_s"][a]
    # the identified delay and the feasible reference are recorded
    assert 0.02 < mf["feedforward"]["delay_s"]["x"] < 0.3
    assert mf["feasible"]["kind"] == "feasible" and mf["feasible"]["max_deviation_m"] < 0.02
    assert set(mf["feasible"]["mse"]) == {"x", "z"} and set(mf["feasible"]["dtw"]) == {"x", "z"}


@pytest.mark.unit
def test_feasible_reference_keeps_the_limits_and_stays_close():
    from hil.replay.tracking import feasible_limits
    from safety.feasible import feasible_reference
    from safety.placement import place

    placed = place(load_trajectory("S7-T2"), DEFAULT_PROFILE)
    lim = feasible_limits(DEFAULT_PROFILE)
    fp = feasible_reference(placed.t, placed.pos, DEFAULT_PROFILE, lim)
    tol = 1.02  # the polygons are inscribed; 2% for the solver's tolerance
    assert np.linalg.norm(fp.vel, axis=1).max() <= lim.max_speed * tol
    assert np.linalg.norm(fp.acc, axis=1).max() <= lim.max_accel * tol
    assert fp.acc[:, 2].min() >= -lim.max_down_accel * tol
    assert fp.pos[0].tolist() == pytest.approx(placed.pos[0].tolist(), abs=1e-6)
    assert fp.max_deviation_m < 0.02


@pytest.mark.sim
def test_learning_reduces_the_error_over_iterations():
    from hil.batch.learn import learn_emulator

    r = learn_emulator(load_trajectory("S9-T2"), DEFAULT_PROFILE, "lee", 3)
    first, best = r.history[0], r.history[r.best]
    assert r.best > 0
    assert best.mse_x + best.mse_z < 0.8 * (first.mse_x + first.mse_z)
    assert r.correction.delta.shape == (load_trajectory("S9-T2").n, 3)


@pytest.mark.sim
def test_correction_file_round_trips_and_applies(tmp_path):
    traj = load_trajectory("S9-T2")
    t = np.asarray(traj.t) - traj.t[0]
    delta = np.zeros((traj.n, 3))
    delta[:, 0] = 1e-4 * np.sin(t)
    path = write_correction(tmp_path / "c.csv", Correction("S9-T2", "pid", t, delta))
    back = read_correction(path)
    assert (back.trajectory, back.controller) == ("S9-T2", "pid")
    assert np.allclose(back.t, t, atol=1e-6) and np.allclose(back.delta, delta, atol=1e-9)
    out = tmp_path / "run"
    assert main(["simulate", "S9-T2", "--controller", "pid", "--correction", str(path), "--out", str(out)]) == 0
    assert _metrics(out)["mode"] == "learned"
    assert read_correction(out / "correction.csv").delta.shape == delta.shape


BAD = {
    "no magic": "t,dx,dy,dz\n0,0,0,0\n",
    "no trajectory": "# kickflight-correction v1\n# controller: pid\nt,dx,dy,dz\n0,0,0,0\n",
    "bad header": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: pid\nt,x,y\n0,0,0\n",
    "short row": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: pid\nt,dx,dy,dz\n0,0,0\n",
    "nan": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: pid\nt,dx,dy,dz\n0,nan,0,0\n",
    "t backwards": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: pid\nt,dx,dy,dz\n0,0,0,0\n0,0,0,0\n",
    "wrong length": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: pid\nt,dx,dy,dz\n0,0,0,0\n",
    "other controller": "# kickflight-correction v1\n# trajectory: S9-T2\n# controller: lee\nt,dx,dy,dz\n0,0,0,0\n",
}


@pytest.mark.unit
@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed_correction_is_one_error_line_exit_2(tmp_path, capsys, case):
    path = tmp_path / "bad.csv"
    path.write_text(BAD[case])
    rc = main(["simulate", "S9-T2", "--controller", "pid", "--correction", str(path), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error:") and str(path) in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.sim
def test_check_judges_the_feasible_reference(capsys):
    assert main(["check", "S2-T4", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["figures"]["shaping_max_m"] < 0.002 and "guard_shaping_max_m" in rep["figures"]
    assert any(r["quantity"] == "feasible reference" for r in rep["rows"])
    assert main(["check", "S5-T2"]) == 3  # quick sustained kicks: 24 mm even when planned over the whole path
    assert "feasible reference" in capsys.readouterr().err


@pytest.mark.sim
def test_a_vehicle_leaving_the_fence_is_a_reported_breach_exit_1(tmp_path, capsys):
    # a 10 cm step onto the fence face, no margin: mellinger overshoots it by ~5 mm
    t = np.arange(0, 4, 1 / 30)
    traj = Trajectory(t=t, x=np.where(t > 0.5, 0.1, 0.0), z=0 * t, fps=30.0, id="step", source="test")
    tp = tmp_path / "step.csv"
    write_csv(traj, tp)
    prof = tmp_path / "lab.toml"
    prof.write_text("[fence]\nmin = [-1.0, -1.0, 0.2]\nmax = [0.1, 1.0, 2.0]\nmargin = 0.0\n")
    out = tmp_path / "run"
    rc = main(["simulate", str(tp), "--controller", "mellinger", "--profile", str(prof), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and "outside the fence" in err
    m = _metrics(out)
    assert m["safety"]["fence_breaches"] > 0 and m["safety"]["failsafe"].startswith("breach")
    assert "breach" in (out / "report.md").read_text()


@pytest.mark.unit
def test_floor_contact_is_counted():
    from hil.batch.simulate import watch

    prof = profile_from_mapping({})
    t = np.array([0.0, 0.1, 0.2])
    pos = np.array([[0, 0, 1.0], [0, 0, 0.3], [0, 0, 0.005]])
    b = watch(t, pos, prof, ground_z=0.0)
    assert (b.floor, b.fence) == (1, 1) and "outside the fence" in b.first  # 0.005 m is also below fence min z


@pytest.mark.unit
def test_simulate_starts_settled_within_2_mm(tmp_path):
    from firmware_model.crazyflie.params import crazyflie2
    from firmware_model.crazyflie.simulator import simulate_track

    t = np.arange(0, 0.2, 1 / 30)
    pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    for c in ("pid", "mellinger", "lee"):
        start = simulate_track(crazyflie2(), c, t, pos).pos[0]
        assert np.abs(start - pos[0]).max() <= 0.002, c


@pytest.mark.sim
def test_learning_from_a_recorded_run_directory_lowers_the_error(tmp_path):
    first, second, corr = tmp_path / "r1", tmp_path / "r2", tmp_path / "c.csv"
    assert main(["simulate", "S9-T2", "--controller", "mellinger", "--feedforward", "--out", str(first)]) == 0
    assert main(["learn", "S9-T2", "--controller", "mellinger", "--runs", str(first), "-o", str(corr)]) == 0
    assert main(["simulate", "S9-T2", "--controller", "mellinger", "--correction", str(corr), "--out", str(second)]) == 0
    m1, m2 = _metrics(first), _metrics(second)
    assert m2["mode"] == "learned"
    assert m2["mse"]["x"] + m2["mse"]["z"] < 0.8 * (m1["mse"]["x"] + m1["mse"]["z"])


@pytest.mark.sim
@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_a_held_offset_commanded_through_the_inverse_ends_within_1_mm(controller):
    # the identified model's DC gain was 1.185 (pid z) and 0.85 (lee z): the inverse then held 51 or 71 mm for 60
    from firmware_model.crazyflie.simulator import simulate_track
    from hil.batch.simulate import estimate_model, vehicle_params
    from hil.replay.tracking import command, emulator_model

    fps = 30.0
    t = np.arange(0.0, 70.0, 1.0 / fps)
    model = emulator_model(DEFAULT_PROFILE, controller, fps)
    for k in (0, 2):
        ref = np.tile([0.0, 0.0, 1.0], (t.size, 1))
        ref[:, k] += 0.06 * 0.5 * (1.0 - np.cos(np.pi * np.clip(t - 1.0, 0.0, 1.0)))  # 60 mm in 1 s, then held
        cmd = command(t, ref, model)
        assert cmd.pos[-1, k] - ref[0, k] == pytest.approx(0.06, abs=1e-4)  # the model ends where the vehicle does
        y = simulate_track(vehicle_params(DEFAULT_PROFILE), controller, t, cmd.pos, vel=cmd.vel, acc=cmd.acc,
                           estimate=estimate_model(DEFAULT_PROFILE)).pos
        # the last 8 s: a period of pid's few-mm limit cycle. 70 s: after the command's 2 mm overshoot the
        # emulated lee z sags ~15 mm for ~40 s (with or without feedforward; a raw step does not), then returns
        end = float(np.mean(y[t >= 62.0, k]) - ref[0, k])
        assert end == pytest.approx(0.06, abs=0.001), ("xyz"[k], end)


@pytest.mark.sim
@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
def test_feedforward_starts_at_rest_on_the_ankle_start(controller):
    # the unpinned inverse put pid's first setpoint 24 mm (S2-T4) to 42 mm (S7-T2) off the ankle's first point
    from hil.replay.plan import build_plan

    for trial in ("S2-T4", "S7-T2"):
        plan = build_plan(load_trajectory(trial), DEFAULT_PROFILE, True, controller)
        assert np.abs(plan.pos[0] - plan.ref[0]).max() < 1e-9, trial
        if plan.vel is not None and plan.acc is not None:
            assert not plan.vel[0].any() and not plan.acc[0].any()


@pytest.mark.sim
def test_check_warns_of_kicks_beyond_the_bandwidth_with_the_size_flown(tmp_path, capsys):
    # 2.3 Hz, 45 mm kicks need 9.4 m/s^2, above limits.max_accel 8: check passed them silently, flown smaller
    t = np.arange(0.0, 8.0, 1.0 / 30.0)
    fade = np.clip(t, 0.0, 1.0) * np.clip(8.0 - t, 0.0, 1.0)
    path = tmp_path / "fast.csv"
    write_csv(Trajectory(t=t, x=0 * t, z=0.045 * np.sin(2 * np.pi * 2.3 * t) * fade, fps=30.0, id="fast",
                         source="test"), path)
    assert main(["check", str(path), "--controller", "pid"]) == 0  # a warning, not a refusal
    err = [line for line in capsys.readouterr().err.splitlines() if "bandwidth" in line]
    assert len(err) == 1 and err[0].startswith("warning: fast: z kicks of 2.3 Hz, 44 mm") and "flown at" in err[0]
    assert main(["check", str(path), "--controller", "pid", "--json"]) == 0
    (b,) = json.loads(capsys.readouterr().out)["bandwidth"]
    assert b["axis"] == "z" and b["bandwidth_hz"] < b["freq_hz"] and 0.4 < b["flown_fraction"] < 0.8
    assert main(["check", "S2-T4", "--controller", "pid", "--json"]) == 0  # 1 Hz kicks: flown whole, no warning
    assert json.loads(capsys.readouterr().out)["bandwidth"] == []
