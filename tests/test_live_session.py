"""`hil live` on the emulated vehicle, fed by `hil pose replay` over real zenoh on loopback (real time, few).

The source waits for the session's subscriber (the vehicle is then in the air), so each test is one trial's
length of live flight after a takeoff. Assertions are about what a user sees (exit code, the run directory,
the outliers rejected, the landing), never about timing tighter than a loaded shared machine keeps.
"""

from __future__ import annotations

import csv
import signal
import time
from pathlib import Path

import json

import pytest
from fly_support import Running, flight_rows, hil, metrics

from hil.live.record import LATENCY_COLUMNS
from hil.rundir.mcap_log import read_mcap

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
KEY = "pose/infant1/ankle_left"


def _source(instance: int, *extra: str) -> Running:
    return Running(hil("pose", "replay", "S3-T3", "--key", KEY, "--instance", str(instance),
                       "--wait-subscriber", "180", *extra))


def _live(out: Path, instance: int, *extra: str) -> Running:
    return Running(hil("live", "--vehicle", "emulated", "--pose", KEY, "--instance", str(instance),
                       "--controller", "mellinger", "--vehicle-delay", "0.13", "--out", str(out), *extra))


def test_live_mirror_follows_a_replayed_camera_and_rejects_its_faults(tmp_path, instance):
    out = tmp_path / "run"
    with _source(instance, "--drop", "0.05", "--low-confidence", "0.05", "--outliers", "0.05",
                 "--outlier-m", "0.2", "--seed", "3") as src, _live(out, instance) as run:
        code, stdout, stderr = run.finish(240)
        src_code, _, src_err = src.finish(30)
    assert code == 0, stderr
    assert src_code == 0, src_err
    m = metrics(out)
    live = m["live"]
    assert live["ended_by"] == "the source ended the stream"
    counts = live["samples"]
    assert counts["confidence"] > 0 and counts["jump"] > 0  # the injected faults never reached the guard
    assert counts["accepted"] + counts["confidence"] + counts["jump"] == counts["received"]
    assert m["fly"]["landed"] and m["safety"]["breaches"] == 0
    rows = flight_rows(out)
    assert len(rows) > 0.8 * counts["accepted"]
    # the vehicle followed the ankle: placed in the lab it moves, and the vehicle stays near it
    assert m["mse"]["x"] is not None and m["mse"]["x"] < 2e-3 and m["mse"]["z"] < 2e-3
    with open(out / "latency.csv") as fh:
        lat = list(csv.DictReader(fh))
    assert tuple(lat[0]) == LATENCY_COLUMNS and len(lat) == counts["received"]
    assert live["latency"]["pose_to_setpoint_us"]["p50"] < 20000  # a sample is flown as it arrives


def test_live_hovers_then_lands_when_the_pose_is_lost(tmp_path, instance):
    out = tmp_path / "run"
    with _source(instance, "--dropout", "3:30") as src, _live(out, instance, "--pose-timeout", "0.5",
                                                               "--hover", "1") as run:
        code, _, stderr = run.finish(240)
        src.finish(60)
    assert code == 1, stderr
    assert "pose lost" in stderr.splitlines()[-1]
    m = metrics(out)
    assert m["safety"]["failsafe"]["kind"] == "pose"
    assert m["fly"]["landed"]


def test_live_protocol_rewards_kicks_only_in_acquisition_and_reports_the_rates(tmp_path, instance):
    protocol = tmp_path / "protocol.toml"
    protocol.write_text('[[phase]]\nname = "baseline"\nduration_s = 6\nrule = "none"\n'
                        '[[phase]]\nname = "acquisition"\nduration_s = 12\nrule = "reward"\n'
                        '[[phase]]\nname = "extinction"\nduration_s = 6\nrule = "none"\n')
    out = tmp_path / "run"
    with Running(hil("pose", "replay", "S6-T1", "--key", KEY, "--instance", str(instance), "--wait-subscriber",
                     "180", "--drop", "0.03", "--outliers", "0.02")) as src, \
            _live(out, instance, "--protocol", str(protocol)) as run:
        code, _, stderr = run.finish(240)
        src.finish(60)
    assert code == 0, stderr
    m = metrics(out)
    assert m["live"]["ended_by"] == "the last phase ended" and m["safety"]["breaches"] == 0 and m["fly"]["landed"]
    with open(out / "phases.csv") as fh:
        phases = list(csv.DictReader(fh))
    assert [p["name"] for p in phases] == ["baseline", "acquisition", "extinction"]
    assert all(int(p["kicks"]) > 0 for p in phases)  # S6-T1 kicks throughout: each phase counts them
    with open(out / "rewards.csv") as fh:
        rewards = list(csv.DictReader(fh))
    assert rewards and {r["phase"] for r in rewards} == {"acquisition"}
    assert any(r["outcome"] == "flown" for r in rewards)
    # the vehicle bobbed: above its hover height while rewarding, as the telemetry shows
    with open(out / "telemetry.csv") as fh:
        z = [float(r["z"]) for r in csv.DictReader(fh) if r["source"] == "vehicle" and r["z"]]
    assert max(z) > 1.0 + 0.03
    report = (out / "report.md").read_text()
    assert "## Live session" in report and "| acquisition | reward |" in report
    assert (out / "plots" / "kick_rate.png").stat().st_size > 1000
    # session.mcap carries the session as the csv files have it: every sample, kick, reward and phase
    got = _mcap_topics(out)
    assert [d["phase"] for d in got["/live/phase"]] == ["baseline", "acquisition", "extinction"]
    with open(out / "kicks.csv") as fh:
        kicks = list(csv.DictReader(fh))
    assert len(got["/kick"]) == len(kicks) and [d["phase"] for d in got["/kick"]] == [k["phase"] for k in kicks]
    assert [d["outcome"] for d in got["/reward"]] == [r["outcome"] for r in rewards]
    samples = m["live"]["samples"]
    assert len(got["/pose"]) == samples["received"]
    assert sum(not d["accepted"] for d in got["/pose"]) == samples["confidence"] + samples["jump"]
    assert got["/flight"] and got["/setpoint"] and any(d["kind"] == "end" for d in got["/events"])


def _mcap_topics(out: Path) -> dict[str, list[dict]]:
    contents = read_mcap(out / "session.mcap")
    assert contents.complete
    topic = {c.id: c.topic for c in contents.channels}
    got: dict[str, list[dict]] = {}
    for msg in contents.messages:
        got.setdefault(topic[msg.channel_id], []).append(json.loads(msg.data))
    return got


def test_ctrl_c_during_a_live_session_lands_and_writes_the_run_directory(tmp_path, instance):
    out = tmp_path / "run"
    with _source(instance) as src, _live(out, instance) as run:
        run.wait_line(r"live: mirror", 180)
        time.sleep(3.0)
        run.proc.send_signal(signal.SIGINT)
        code, _, stderr = run.finish(120)
        src.proc.send_signal(signal.SIGTERM)
        src.finish(30)
    assert code == 1, stderr
    assert "interrupted by SIGINT" in stderr.splitlines()[-1]
    m = metrics(out)
    assert m["fly"]["landed"] and m["live"]["samples"]["accepted"] > 0
    assert len(flight_rows(out)) > 0 and (out / "latency.csv").exists()
