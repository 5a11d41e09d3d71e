"""`hil tune`: a seeded study is reproducible, its GAINS.toml flies what the report says, constraints bite."""

import csv
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from hil.batch.tune_eval import TrialSet, evaluate
from hil.cli import main
from hil.inputs.gains import load_gains

TRIALS = ["S9-T2", "S7-T2"]


def _tune(tmp_path, name, *extra):
    out = tmp_path / f"{name}.toml"
    rc = main(["tune", *TRIALS, "--controller", "pid", "--budget", "12", "--batch", "4", "--window", "5",
               "--jobs", "2", "-o", str(out), *extra])
    assert rc == 0
    return out


@pytest.mark.integration
def test_a_seeded_study_is_reproducible_and_its_gains_fly_what_the_report_says(tmp_path, capsys):
    a = _tune(tmp_path, "a", "--seed", "3")
    b = _tune(tmp_path, "b", "--seed", "3")
    _tune(tmp_path, "c", "--seed", "4")
    printed = capsys.readouterr().out
    assert "whole trials: mean MSE" in printed
    assert a.read_text() == b.read_text()
    assert (tmp_path / "a-tune" / "trials.csv").read_text() == (tmp_path / "b-tune" / "trials.csv").read_text()
    assert (tmp_path / "a-tune" / "trials.csv").read_text() != (tmp_path / "c-tune" / "trials.csv").read_text()
    assert sorted(p.name for p in (tmp_path / "a-tune").iterdir()) == ["history.png", "per_trial.csv", "report.md",
                                                                     "trials.csv"]
    with open(tmp_path / "a-tune" / "trials.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 12 and rows[0]["posCtlPid.xKp"] == "2"  # evaluation 0: the firmware's defaults
    best = min((r for r in rows if r["feasible"] == "1"), key=lambda r: float(r["objective_mse"]))
    assert float(best["objective_mse"]) <= float(rows[0]["objective_mse"])
    # GAINS.toml holds the best evaluation's gains, by firmware names, both axes written
    gains = load_gains(a)
    assert gains.tables["pid"]["posCtlPid.xKp"] == gains.tables["pid"]["posCtlPid.yKp"]
    assert gains.tables["pid"]["posCtlPid.xKp"] == pytest.approx(float(best["posCtlPid.xKp"]), rel=1e-8)
    # `simulate --gains` flies the whole trial exactly as the report's "best" column says
    with open(tmp_path / "a-tune" / "per_trial.csv") as fh:
        per_trial = {r["trial"]: r for r in csv.DictReader(fh)}
    run = tmp_path / "run"
    assert main(["simulate", "S9-T2", "--controller", "pid", "--gains", str(a), "--out", str(run)]) == 0
    m = json.loads((run / "metrics.json").read_text())
    assert 0.5 * (m["mse"]["x"] + m["mse"]["z"]) == pytest.approx(float(per_trial["S9-T2"]["mse_best"]), rel=1e-3)


@pytest.mark.unit
def test_constraints_flag_saturation_fence_and_hover():
    ts = TrialSet(("S9-T2",), "pid", False, None, 5.0, 0.5, 0.01)
    ok = evaluate(ts, "mse", {})
    assert ok.feasible and ok.constraints[0] < 0 and ok.constraints[2] == 0.0
    # lee told the vehicle weighs 200 g: it asks for 7x hover thrust, the motors sit at the cap and it
    # climbs out of the fence (no settling: the climb starts on the track)
    climb = evaluate(dataclasses.replace(ts, controller="lee", settle_s=0.0), "mse", {"CF_LEE_MASS": 0.2})
    assert not climb.feasible and climb.constraints[0] > 0 and climb.constraints[2] > 0
    assert max(climb.saturation) > 0.01
    # a position loop with a 3 s time constant: the 5 cm hover step is not settled within 1 cm after 3 s
    slow = evaluate(ts, "mse", {"CF_PID_XY_KP": 0.3})
    assert not slow.feasible and slow.constraints[1] > 0


@pytest.mark.unit
def test_each_objective_is_its_trial_mean_and_softer_gains_lag_more():
    ts = TrialSet(("S9-T2", "S7-T2"), "lee", False, None, 8.0, 0.5, 0.01)
    soft = {"CF_LEE_KP_XY": 2.0, "CF_LEE_KP_Z": 2.0}
    for objective in ("mse", "dtw", "lag"):
        base = evaluate(ts, objective, {}, metrics=("mse", "dtw", "lag"))
        assert base.objective == pytest.approx(np.mean(base.scores[objective])) and base.objective > 0
        assert set(base.scores) == {"mse", "dtw", "lag"} and len(base.scores["dtw"]) == 2
    assert evaluate(ts, "lag", soft).objective > evaluate(ts, "lag", {}).objective + 0.05


@pytest.mark.integration
@pytest.mark.parametrize("args, needle", [
    (["--objective", "speed"], "--objective"),
    (["--budget", "0"], "--budget"),
    (["--controller", "brescianini"], "--controller"),
    (["--executor", "dask:/x"], "--executor"),
    (["-o", "/nonexistent/dir/g.toml"], "does not exist"),
])
def test_bad_options_are_one_error_line_and_exit_2(tmp_path, args, needle):
    base = {"--controller": "pid", "-o": str(tmp_path / "g.toml")}
    for k in list(base):
        if k in args:
            del base[k]
    argv = ["tune", "S9-T2", *[x for kv in base.items() for x in kv], *args]
    proc = subprocess.run([sys.executable, "-m", "hil", *argv], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1 and needle in proc.stderr
    assert not (tmp_path / "g.toml").exists()
