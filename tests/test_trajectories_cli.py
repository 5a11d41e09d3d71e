"""`hil trajectories show`: figures after smoothing, JSON, and the PNG plot."""

from __future__ import annotations

import json

import pytest

from hil.cli import main


@pytest.mark.unit
def test_show_prints_an_aligned_table_of_figures(capsys):
    assert main(["trajectories", "show", "S5-T2"]) == 0
    out = capsys.readouterr().out.splitlines()
    keys = [ln[:12].strip() for ln in out]
    assert keys == ["trajectory", "source", "fps", "samples", "duration", "x range", "z range", "peak speed", "peak accel"]
    assert out[4].split()[1:] == ["8.60", "s"]
    assert all(ln[12] != " " for ln in out)  # values start in one column


@pytest.mark.unit
def test_show_json_has_ranges_and_smoothed_peaks(capsys):
    assert main(["trajectories", "show", "S4-T1", "--json"]) == 0
    fig = json.loads(capsys.readouterr().out)
    assert fig["id"] == "S4-T1" and fig["fps"] == 30.0 and fig["samples"] == 357 and fig["source"] == "synthetic"
    assert fig["x_range_m"][0] <= 0.0 <= fig["x_range_m"][1]
    assert 0.3 < fig["peak_speed_mps"] < 0.95 and 2.0 < fig["peak_accel_mps2"] < 30.0


@pytest.mark.sim
def test_show_plot_writes_a_png(tmp_path, capsys):
    png = tmp_path / "plots" / "s2.png"
    assert main(["trajectories", "show", "S2-T4", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert str(png) in capsys.readouterr().out
    assert [p.name for p in png.parent.iterdir()] == ["s2.png"]  # no temp file left


@pytest.mark.unit
def test_show_plot_refuses_a_non_png_name(tmp_path, capsys):
    rc = main(["trajectories", "show", "S2-T4", "--plot", str(tmp_path / "plot.jpg")])
    assert rc == 2 and "--plot" in capsys.readouterr().err
