"""The bundled synthetic dataset: the paper's ids and durations, per-trial character, byte-exact regeneration."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from hil.cli import main
from trajectories import dataset, load_trajectory
from trajectories.smoothing import smooth

# paper Table I, bold segments
PAPER = {"S1-T1": 25.33, "S2-T1": 9.98, "S2-T4": 10.24, "S2-T5": 9.74, "S3-T3": 9.31, "S4-T1": 11.87, "S5-T2": 8.60,
         "S6-T1": 30.73, "S7-T2": 8.17, "S8-T1": 163.33, "S9-T1": 46.98, "S9-T2": 9.54, "S10-T1": 20.92}


@pytest.mark.unit
def test_thirteen_trials_with_the_papers_ids_durations_and_video_rates():
    assert dataset.bundled_ids() == tuple(PAPER)
    for tid, duration in PAPER.items():
        traj = load_trajectory(tid)
        assert traj.fps in (29.97, 30.0)
        assert round(traj.duration, 2) == duration, tid
        assert traj.n == dataset.trial(tid).samples
        assert traj.source == "synthetic"
        assert traj.x[0] == 0.0 and traj.z[0] == 0.0


@pytest.mark.unit
def test_shipped_files_regenerate_byte_for_byte(capsys):
    assert dataset.main(["--check"]) == 0
    assert "match the generator byte for byte" in capsys.readouterr().out


@pytest.mark.unit
def test_check_fails_when_a_shipped_file_was_edited(tmp_path, monkeypatch, capsys):
    copy = tmp_path / "data"
    shutil.copytree(dataset.DATA_DIR, copy)
    f = copy / "S3-T3.csv"
    f.write_text(f.read_text().replace("0.000000,0.000000,0.000000", "0.000000,0.000001,0.000000", 1))
    monkeypatch.setattr(dataset, "DATA_DIR", copy)
    assert dataset.main(["--check"]) == 1
    assert "S3-T3.csv" in capsys.readouterr().err


@pytest.mark.unit
def test_samples_are_whole_pixels_of_the_simulated_video():
    traj = load_trajectory("S2-T4")
    px = float(traj.metadata["m_per_px"])
    for arr in (traj.x, traj.z):
        steps = arr / px
        assert np.allclose(steps, np.round(steps), atol=1e-6)


@pytest.fixture(scope="module")
def figures():
    out = {}
    for tid in dataset.bundled_ids():
        traj = load_trajectory(tid)
        sm = smooth(traj)
        out[tid] = (traj, sm)
    return out


@pytest.mark.sim
def test_kinematics_stay_within_published_infant_ranges(figures):
    for tid, (traj, sm) in figures.items():
        assert sm.speed.max() <= 0.95, tid  # peak ankle speed ~0.9 m/s
        assert sm.accel.max() <= 30.0, tid
        span = max(np.ptp(traj.x), np.ptp(traj.z))
        assert 0.02 <= span <= 0.19, tid  # ankle excursions 3-19 cm (held trials drift ~2 cm)
    assert max(sm.accel.max() for _, sm in figures.values()) >= 10.0  # vigorous kicks reach 10+ m/s^2


@pytest.mark.unit
def test_each_trial_has_the_character_the_paper_reports(figures):
    s4, s4s = figures["S4-T1"]
    assert np.ptp(s4.x) < 0.25 * np.ptp(s4.z)  # knee at ~90 deg: almost no x motion
    s5, s5s = figures["S5-T2"]
    assert np.mean(s5s.speed > 0.2) > 0.6  # quick sustained cyclic pattern: moving most of the time
    for held in ("S2-T1", "S2-T5", "S3-T3", "S9-T1", "S9-T2"):
        assert np.mean(figures[held][1].speed < 0.05) > 0.6, held  # mostly a held posture
        assert figures[held][1].speed.max() < 0.3, held
    s9 = figures["S9-T1"][0]
    assert np.median(s9.z) <= 0.0  # held flexion: kicks extend the leg (down and away)
    assert figures["S8-T1"][0].duration > 160


@pytest.mark.unit
def test_list_shows_thirteen_synthetic_trials_with_durations(capsys):
    assert main(["trajectories", "list"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith("S")]
    assert len(lines) == 13
    assert lines[9].split()[:5] == ["S8-T1", "163.33", "29.97", "4896", "synthetic"]
    assert "synthetic" in out.splitlines()[-1]


@pytest.mark.unit
def test_list_json_is_machine_readable(capsys):
    assert main(["trajectories", "list", "--json"]) == 0
    items = json.loads(capsys.readouterr().out)
    assert [it["id"] for it in items] == list(PAPER)
    assert {it["source"] for it in items} == {"synthetic"}
    assert {it["id"]: it["duration_s"] for it in items} == PAPER
