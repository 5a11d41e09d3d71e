"""The run directory: exact layout and metrics.json keys, crash-safe flight.csv, `hil report DIR` re-renders."""

import json
import textwrap

import numpy as np
import pytest
from fly_support import kill_9_after

from hil.cli import main
from hil.rundir.directory import FLIGHT_COLUMNS, RunWriter, read_flight_csv, render_report

CONTRACT_KEYS = ["trajectory", "controller", "mode", "vehicle", "mse", "dtw", "samples", "duration_s", "lag_s",
                 "setpoint_rate_hz", "send_jitter_ms", "safety"]


def _flight(n=150, fps=30.0):
    t = np.arange(n) / fps
    ref = np.column_stack([0.04 * np.sin(2 * t), np.zeros(n), 1.0 + 0.03 * np.sin(3 * t)])
    meas = np.column_stack([0.04 * np.sin(2 * (t - 0.05)), np.zeros(n), 1.0 + 0.03 * np.sin(3 * (t - 0.05))])
    return t, ref, meas


def _write_run(d, **extra):
    t, ref, meas = _flight()
    w = RunWriter(d, trajectory="S2-T4", controller="mellinger", mode="position", vehicle="in-process")
    w.add_many(t, ref, meas)
    return w.finish(extra or None), (t, ref, meas)


@pytest.mark.sim
def test_run_directory_has_the_contract_layout_and_exact_metrics_keys(tmp_path):
    d = tmp_path / "run"
    m, (t, ref, meas) = _write_run(d)
    assert sorted(p.name for p in d.iterdir()) == ["flight.csv", "metrics.json", "plots", "report.md"]
    assert sorted(p.name for p in (d / "plots").iterdir()) == ["dtw_alignment.png", "dtw_cost.png", "tracking.png"]
    data = json.loads((d / "metrics.json").read_text())
    assert list(data) == CONTRACT_KEYS
    assert (data["trajectory"], data["controller"], data["mode"], data["vehicle"]) == (
        "S2-T4", "mellinger", "position", "in-process")
    for k in ("mse", "dtw", "lag_s"):
        assert sorted(data[k]) == ["x", "z"] and all(isinstance(v, float) for v in data[k].values())
    assert sorted(data["send_jitter_ms"]) == ["max", "p50", "p99"]
    assert data["safety"] == {"clamped": 0, "breaches": 0, "failsafe": None}
    assert data["samples"] == 150 and data["setpoint_rate_hz"] == pytest.approx(30.0, rel=1e-4)
    assert data["lag_s"]["x"] == pytest.approx(0.05, abs=0.01)
    assert data["mse"]["z"] == pytest.approx(float(np.mean((ref[:, 2] - meas[:, 2]) ** 2)), rel=1e-3)
    lines = (d / "flight.csv").read_text().splitlines()
    assert lines[0] == ",".join(FLIGHT_COLUMNS) and len(lines) == 151
    assert "![tracking](plots/tracking.png)" in (d / "report.md").read_text()


@pytest.mark.sim
def test_extra_metrics_from_a_flight_pass_through(tmp_path):
    _write_run(tmp_path / "run", setpoint_rate_hz=29.5, send_jitter_ms={"p50": 0.1, "p99": 0.4, "max": 0.9},
               safety={"clamped": 2, "breaches": 1, "failsafe": "land: mocap lost"})
    data = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert list(data) == CONTRACT_KEYS
    assert data["setpoint_rate_hz"] == 29.5 and data["send_jitter_ms"]["p99"] == 0.4
    assert data["safety"] == {"clamped": 2, "breaches": 1, "failsafe": "land: mocap lost"}
    assert "land: mocap lost" in (tmp_path / "run" / "report.md").read_text()


@pytest.mark.unit
def test_a_run_without_samples_still_writes_valid_metrics(tmp_path):
    w = RunWriter(tmp_path / "empty", trajectory="S2-T4", controller="pid", mode="position", vehicle="emulated")
    m = w.finish()
    data = json.loads((tmp_path / "empty" / "metrics.json").read_text())
    assert data["samples"] == 0 and data["mse"] == {"x": None, "z": None} and m.samples == 0


WRITER = textwrap.dedent(
    """
    import sys, time
    from hil.rundir.directory import RunWriter
    w = RunWriter(sys.argv[1], trajectory="S2-T4", controller="pid", mode="position", vehicle="emulated")
    start = time.monotonic()
    print(start, flush=True)
    while True:
        now = time.monotonic() - start
        w.add(now, (0.0, 0.0, 1.0), (0.001, 0.0, 0.999))
        time.sleep(0.005)
    """
)


@pytest.mark.integration
def test_flight_csv_is_valid_after_kill_9_and_loses_at_most_the_last_second(tmp_path):
    d = tmp_path / "killed"
    killed_at = kill_9_after(WRITER, str(d), 2.3)
    flight = read_flight_csv(d / "flight.csv")  # raises on any partial or malformed line
    assert flight.n > 50
    assert flight.t[-1] >= killed_at - 1.0


@pytest.mark.sim
def test_hil_report_re_renders_report_and_plots(tmp_path, capsys):
    d = tmp_path / "run"
    _write_run(d)
    (d / "report.md").unlink()
    for p in (d / "plots").iterdir():
        p.unlink()
    before = json.loads((d / "metrics.json").read_text())
    assert main(["report", str(d)]) == 0
    assert "report:" in capsys.readouterr().out
    assert (d / "report.md").exists() and len(list((d / "plots").glob("*.png"))) == 3
    assert json.loads((d / "metrics.json").read_text()) == before
    assert render_report(d).trajectory == "S2-T4"


def _error_line(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:"), err
    return rc, err[0]


@pytest.mark.sim
def test_hil_report_errors_name_the_directory_file_and_line(tmp_path, capsys):
    rc, msg = _error_line(["report", str(tmp_path / "nope")], capsys)
    assert rc == 2 and "no such run directory" in msg
    d = tmp_path / "run"
    _write_run(d)
    lines = (d / "flight.csv").read_text().splitlines()
    lines[5] = "0.2,1,2,oops,4,5,6"
    (d / "flight.csv").write_text("\n".join(lines) + "\n")
    rc, msg = _error_line(["report", str(d)], capsys)
    assert rc == 2 and "flight.csv line 6" in msg
    (d / "flight.csv").unlink()
    rc, msg = _error_line(["report", str(d)], capsys)
    assert rc == 2 and "flight.csv: missing" in msg
    _write_run(d)
    (d / "metrics.json").write_text('{"trajectory": "S2-T4",\n  oops}')
    rc, msg = _error_line(["report", str(d)], capsys)
    assert rc == 2 and "metrics.json line 2" in msg


@pytest.mark.unit
def test_writer_refuses_rows_the_reader_would_refuse(tmp_path):
    w = RunWriter(tmp_path / "r", trajectory="S2-T4", controller="pid", mode="position", vehicle="emulated")
    w.add(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="non-finite"):
        w.add(0.1, (0.0, 0.0, 1.0), (float("nan"), 0.0, 1.0))
    with pytest.raises(ValueError, match="t must increase"):
        w.add(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 1.0))
    w.close()
    assert read_flight_csv(tmp_path / "r" / "flight.csv").n == 1


@pytest.mark.sim
def test_hil_report_on_a_campaign_directory_points_to_its_runs(tmp_path, capsys):
    camp = tmp_path / "camp"
    _write_run(camp / "S2-T4-pid")
    (camp / "summary.csv").write_text("trajectory\n")
    rc, msg = _error_line(["report", str(camp)], capsys)
    assert rc == 2 and "campaign directory" in msg and "S2-T4-pid" in msg
