"""Kick detection against the generator's annotations, the reward bob, the protocol file (no vehicle)."""

from __future__ import annotations

import numpy as np
import pytest

from hil.live.kicks import Kick, KickDetector, score_detection
from hil.live.pipeline import AnkleFilter
from hil.live.protocol import load_protocol
from hil.live.replay_source import FrameKind, ReplayOptions, plan_frames
from hil.live.reward import Reward
from hil.live.rules import RuleName
from trajectories import load_trajectory
from trajectories.dataset import bundled_ids, generate, kick_annotations
from trajectories.errors import InputError

pytestmark = [pytest.mark.unit]


def test_annotations_mark_strokes_of_the_shipped_trajectory():
    tr = generate("S7-T2")
    marks = kick_annotations("S7-T2")
    assert len(marks) >= 5
    for m in marks:
        assert 0.0 <= m.onset_s < m.peak_s <= tr.t[-1] + 1.0
        i, j = np.searchsorted(tr.t, [m.onset_s, min(m.peak_s, tr.t[-1])])
        moved = np.hypot(tr.x[j] - tr.x[i], tr.z[j] - tr.z[i])
        assert moved > 0.5 * m.amplitude_m  # the ankle really travels the stroke between onset and peak


def _detect(tid: str, opts: ReplayOptions) -> KickDetector:
    plan = plan_frames(load_trajectory(tid), opts)
    f, d = AnkleFilter(), KickDetector()
    for k in range(plan.n):
        if plan.kind[k] is FrameKind.DROPPED:
            continue
        e = f.step(float(plan.t[k]), (float(plan.x[k]), float(plan.z[k])), float(plan.confidence[k]), (0.0, 0.0))
        if e.accepted:
            d.step(float(plan.t[k]), e.filtered, e.velocity)
    return d


def test_detection_on_the_13_trials_with_faults_meets_the_targets():
    opts = ReplayOptions(drop=0.05, low_confidence=0.05, outliers=0.02, seed=1)
    true = found = matched = 0
    errors: list[float] = []
    for tid in bundled_ids():
        d = _detect(tid, opts)
        s = score_detection([(k.onset_s, k.detected_s) for k in d.kicks],
                            [(m.onset_s, m.peak_s) for m in kick_annotations(tid)])
        true, found, matched = true + s.true_kicks, found + s.detected, matched + s.matched
        errors += s.onset_error_s
    assert matched / found >= 0.9 and matched / true >= 0.9
    assert np.percentile(errors, 90) < 0.1


def test_a_held_ankle_with_chatter_is_no_kick():
    d = KickDetector()
    for k in range(300):  # 10 s still, 3 mm of 8 Hz chatter
        t = k / 30
        x = 0.003 * np.sin(2 * np.pi * 8 * t)
        d.step(t, (x, 0.0), (0.003 * 2 * np.pi * 8 * np.cos(2 * np.pi * 8 * t), 0.0))
    assert d.kicks == []


def _kick(speed: float) -> Kick:
    return Kick(onset_s=0.0, detected_s=0.1, peak_s=0.1, amplitude_m=0.05, speed=speed)


def test_reward_bob_follows_vigour_is_fenced_and_returns_to_the_origin():
    r = Reward(origin=(0.0, 0.0, 1.0), fence_top=1.9)
    gentle, vigorous = r.params.height(_kick(0.05)), r.params.height(_kick(0.4))
    assert gentle < vigorous <= r.params.max_height_m
    rec = r.on_kick(10.0, _kick(0.4))
    assert rec.outcome == "flown"
    mid = r.target(10.0 + r.params.duration_s / 2, (0, 0, 0), (0, 0, 0), None)
    assert mid[2] == pytest.approx(1.0 + rec.height_m)
    assert r.on_kick(10.2, _kick(0.4)).outcome == "during reward"
    assert r.target(10.0 + r.params.duration_s + 0.01, (0, 0, 0), (0, 0, 0), None) == (0.0, 0.0, 1.0)
    low = Reward(origin=(0.0, 0.0, 1.85), fence_top=1.9)
    rec = low.on_kick(0.0, _kick(0.4))
    assert rec.outcome == "lowered" and rec.height_m == pytest.approx(0.05)
    assert Reward(origin=(0.0, 0.0, 1.9), fence_top=1.9).on_kick(0.0, _kick(0.4)).outcome == "no room"


def test_protocol_file_gives_phases_and_refuses_unknown_keys(tmp_path):
    good = tmp_path / "p.toml"
    good.write_text('[[phase]]\nname = "baseline"\nduration_s = 180\nrule = "none"\n'
                    '[[phase]]\nname = "acquisition"\nduration_s = 360\nrule = "reward"\n')
    phases = load_protocol(str(good))
    assert [(p.name, p.rule, p.calibrate) for p in phases] == [("baseline", RuleName.NONE, True),
                                                              ("acquisition", RuleName.REWARD, False)]
    bad = tmp_path / "bad.toml"
    bad.write_text('[[phase]]\nname = "baseline"\nduration = 180\nrule = "none"\n')
    with pytest.raises(InputError, match="phase 1: duration: unknown key"):
        load_protocol(str(bad))
    bad.write_text('[[phase]]\nname = "b"\nduration_s = 10\nrule = "dance"\n')
    with pytest.raises(InputError, match="phase 1: rule"):
        load_protocol(str(bad))
