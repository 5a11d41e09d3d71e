"""`hil campaign` on two short trials: the paper's tables, summary.csv, run directories, failures reported."""

import csv
import json

import pytest

import hil.batch.simulate
from hil.cli import main
from trajectories.errors import FlightAborted

pytestmark = pytest.mark.integration

TRIALS = ["S9-T2", "S2-T5"]


def _rows(md):
    return [line for line in md.splitlines() if line.startswith("| ")]


def test_campaign_writes_the_papers_tables_summary_and_run_directories(tmp_path, capsys):
    out = tmp_path / "camp"
    rc = main(["campaign", *TRIALS, "--controllers", "pid,mellinger", "--jobs", "2", "--out", str(out)])
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["mse.md", "dtw.md", "summary.csv", "summary.png", "plots", "S9-T2-pid", "S9-T2-mellinger", "S2-T5-pid", "S2-T5-mellinger"])
    # one comparison figure per trial (paper Fig. 3): the reference and both controllers
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["S2-T5.png", "S9-T2.png"]
    with open(out / "summary.csv") as fh:
        summary = {(r["trajectory"], r["controller"]): r for r in csv.DictReader(fh)}
    assert len(summary) == 4 and all(r["status"] == "ok" for r in summary.values())
    mse_md, dtw_md = (out / "mse.md").read_text(), (out / "dtw.md").read_text()
    assert "1e-3 m^2" in mse_md
    for md, key, scale in ((mse_md, "mse", 1e3), (dtw_md, "dtw", 1.0)):
        rows = _rows(md)
        assert rows[0] == "| | S9-T2 | S2-T5 |"
        assert [r.split("|")[1].strip() for r in rows[1:]] == ["x pid", "x mellinger", "z pid", "z mellinger"]
        for r in rows[1:]:
            axis, ctrl = r.split("|")[1].split()
            for trial, cell in zip(TRIALS, r.split("|")[2:4]):
                metrics = json.loads((out / f"{trial}-{ctrl}" / "metrics.json").read_text())
                assert cell.strip() == f"{metrics[key][axis] * scale:.3f}"
                assert float(summary[(trial, ctrl)][f"{key}_{axis}"]) == pytest.approx(metrics[key][axis], rel=1e-6)
        assert md in printed.out  # both tables are printed at the end


def test_campaign_run_in_a_worker_equals_the_same_run_in_process(tmp_path):
    out = tmp_path / "camp"
    assert main(["campaign", "S9-T2", "S2-T5", "--controllers", "mellinger", "--jobs", "2", "--out", str(out)]) == 0
    spec = hil.batch.simulate.prepare("S9-T2", "mellinger", False, None)
    direct = hil.batch.simulate.run(spec, tmp_path / "direct", plots=False).metrics
    worker = json.loads((out / "S9-T2-mellinger" / "metrics.json").read_text())
    assert worker["mse"] == direct.mse and worker["dtw"] == direct.dtw


def test_a_failing_run_is_reported_and_the_campaign_exits_non_zero(tmp_path, capsys, monkeypatch):
    real_run = hil.batch.simulate.run

    def flaky(spec, out_dir, plots=True):
        if spec.trajectory.id == "S2-T5" and spec.controller == "pid":
            raise FlightAborted("vehicle lost (injected by the test)")
        return real_run(spec, out_dir, plots=False)

    monkeypatch.setattr(hil.batch.simulate, "run", flaky)
    out = tmp_path / "camp"
    rc = main(["campaign", *TRIALS, "--controllers", "pid", "--jobs", "1", "--out", str(out)])
    cap = capsys.readouterr()
    errors = [line for line in cap.err.splitlines() if line.startswith("error:")]
    assert rc == 1 and len(errors) == 1 and "1 of 2 runs failed" in errors[0] and "S2-T5" in errors[0]
    assert "FAILED: vehicle lost" in cap.err
    rows = _rows((out / "mse.md").read_text())
    assert rows[1].split("|")[2].strip() != "failed" and rows[1].split("|")[3].strip() == "failed"
    with open(out / "summary.csv") as fh:
        status = {r["trajectory"]: r["status"] for r in csv.DictReader(fh)}
    assert status["S9-T2"] == "ok" and status["S2-T5"].startswith("failed: vehicle lost")
    assert sorted(p.name for p in (out / "plots").iterdir()) == ["S9-T2.png"]  # none for the failed trial


def test_bad_campaign_inputs_are_refused_before_any_run(tmp_path, capsys):
    out = tmp_path / "camp"
    for argv, needle in (
        (["campaign", "S9-T2", "--controllers", "pid,warp", "--out", str(out)], "warp"),
        (["campaign", "S9-T2", "S77-T1", "--out", str(out)], "S77-T1"),
        (["campaign", "S9-T2", "--jobs", "0", "--out", str(out)], "--jobs"),
    ):
        rc = main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("error:") and needle in err[0]
    assert not out.exists()


def test_campaign_no_plots_writes_tables_only_and_the_same_scores(tmp_path, capsys):
    plotted, bare = tmp_path / "plotted", tmp_path / "bare"
    assert main(["campaign", "S9-T2", "--controllers", "pid,lee", "--jobs", "1", "--out", str(plotted)]) == 0
    assert main(["campaign", "S9-T2", "--controllers", "pid,lee", "--jobs", "2", "--no-plots", "--out", str(bare)]) == 0
    assert not list(bare.rglob("*.png")) and not (bare / "plots").exists()
    assert len(list(plotted.rglob("*.png"))) == 2 * 3 + 1 + 1  # each run's three figures, the comparison, summary.png
    for name in ("mse.md", "dtw.md"):  # one process or two, figures or none: the same numbers
        assert (bare / name).read_text() == (plotted / name).read_text()
    assert "`hil report DIR` renders them" in (bare / "S9-T2-pid" / "report.md").read_text()


def test_campaign_gains_apply_to_their_controller_only(tmp_path, capsys):
    gains = tmp_path / "g.toml"
    gains.write_text('[lee]\n"ctrlLee.Kpos_Px" = 3.5\n"ctrlLee.Kpos_Py" = 3.5\n')  # half the default: the least
    base, tuned = tmp_path / "base", tmp_path / "tuned"
    assert main(["campaign", "S9-T2", "--controllers", "pid,lee", "--no-plots", "--out", str(base)]) == 0
    assert main(["campaign", "S9-T2", "--controllers", "pid,lee", "--no-plots", "--gains", str(gains),
                 "--out", str(tuned)]) == 0
    rows = {d: {r["controller"]: r for r in csv.DictReader(open(d / "summary.csv"))} for d in (base, tuned)}
    assert rows[base]["pid"]["mse_x"] == rows[tuned]["pid"]["mse_x"]
    assert float(rows[tuned]["lee"]["lag_x_s"]) > float(rows[base]["lee"]["lag_x_s"]) + 0.05
