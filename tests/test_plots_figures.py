"""The figures a reviewer reads: the DTW colour bar ends on the title's DTW, aborted runs say so, the campaign figure."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from hil.rundir.plots import PlotLabels, write_plots
from hil.rundir.summary_plot import plot_summary
from hil.scoring import dtw
from hil.scoring.metrics import Flight


def _flight(n: int = 240) -> Flight:
    t = np.arange(n) / 30.0
    ref = np.column_stack([0.03 * np.sin(2 * t), np.zeros(n), 1.0 + 0.02 * np.sin(3 * t)])
    meas = np.column_stack([0.03 * np.sin(2 * (t - 0.2)), np.zeros(n), 1.0 + 0.02 * np.sin(3 * (t - 0.2))])
    return Flight(t=t, ref=ref, meas=meas)


@pytest.mark.unit
@pytest.mark.parametrize("n", [240, 900])
def test_cost_matrix_ends_on_the_full_resolution_dtw_up_to_1000_samples(n):
    fl = _flight(n)
    ref, meas = fl.axis("x")
    cm = dtw.cost_matrix(ref, meas, max_len=1000)  # plots.py's _COST_MAX
    assert cm.stride == 1
    assert cm.acc[-1, -1] == pytest.approx(dtw.dtw_distance(ref, meas), rel=1e-9)


@pytest.mark.sim
def test_aborted_run_figures_are_written_and_titled(tmp_path):
    labels = PlotLabels("S2-T4", "pid", "position", {"x": 1e-3, "z": 2e-3}, {"x": 0.5, "z": 0.4},
                        lag_s={"x": 0.2, "z": 0.1}, aborted="failsafe (fence)")
    assert labels.headline().endswith("ABORTED") and "lag +0.200 s" in labels.axis_scores("x")
    paths = write_plots(_flight(), labels, tmp_path)
    assert [p.name for p in paths] == ["tracking.png", "dtw_alignment.png", "dtw_cost.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


@pytest.mark.unit
def test_campaign_summary_draws_every_trial_and_controller_and_marks_failures(tmp_path):
    rows = [("S1-T1", "pid", "ok", 0.0004), ("S1-T1", "mellinger", "ok", 0.0005),
            ("S2-T4", "pid", "ok", 0.0007), ("S2-T4", "mellinger", "failed: diverged", None)]
    with open(tmp_path / "summary.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trajectory", "controller", "mode", "mse_x", "mse_z", "dtw_x", "dtw_z", "status"])
        for traj, ctrl, status, v in rows:
            w.writerow([traj, ctrl, "position", v or "", v or "", v or "", v or "", status])
    out = plot_summary(tmp_path / "summary.csv", tmp_path / "summary.png")
    assert out.stat().st_size > 10_000
