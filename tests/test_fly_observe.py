"""What a user sees of a `hil fly` session: session.mcap, params.json, the live view, the setpoint zenoh key.

Two flights serve every test here. ``viewed``: with ``--view-port 0``, while
headless Chromium loads the live view and reads the page's data through
BokehJS. ``watched``: with ``--mocap zenoh --feedforward``, while a zenoh
subscriber (a client of the host's printed endpoint, as a user's would be)
collects ``kickflight/<vehicle>/setpoint``. (Not both at once: a browser
rendering next to the mocap bridge starves it on a 2-core CI machine.)
"""

from __future__ import annotations

import json
import threading
import time

import pytest
from browser import PAGE_JS, chromium
from fly_support import Running, hil, metrics, roomy_profile
from instances import flight_slot, held_instance

pytestmark = [pytest.mark.e2e, pytest.mark.slow, pytest.mark.bridge]  # one group (conftest.py)
SPEED = 3.0  # the watched flight, on the mocap bridge
# A headless Chromium rendering next to a flight on two loaded CI cores can starve the emulator for a few hundred
# ms (measured: an 800 ms loop stall at load 10), past the 0.2 s estimate timeout: the viewed flight gets roomy
# failsafe timeouts (it is about what the page shows; failsafes are tested elsewhere) and runs at 1.5x.
VIEWED_SPEED = 1.5
ROOMY = "[failsafe]\nmocap_timeout_s = 1.5\nlink_timeout_s = 3.0\n"


def _short_trial(path) -> str:
    """Write a 3 s kick (2 cm in x and z at 1 Hz, 30 fps) and return its path: the viewed flight stays short."""
    import math

    rows = [f"{k / 30:.6f},{0.02 * math.sin(2 * math.pi * k / 30):.6f},{0.02 * (1 - math.cos(2 * math.pi * k / 30)):.6f}"
            for k in range(91)]
    path.write_text("# kickflight-trajectory v1\n# id: short-kick\n# fps: 30\n# source: synthetic\nt,x,z\n"
                    + "\n".join(rows) + "\n")
    return str(path)


def _fly(out, n: int, *extra: str, speed: float = SPEED, trial: str = "S3-T3") -> Running:
    return Running(hil("fly", trial, "--vehicle", "emulated", "--instance", str(n), "--speed", f"{speed:g}",
                       "--out", str(out), *extra))


def _watch_page(driver, url: str, seen: dict, stop: threading.Event) -> None:
    driver.get(url)
    names = ("reference", "setpoint", "vehicle")
    while not stop.is_set():
        got = driver.execute_script(PAGE_JS, names, "status") or {}
        for name in names:
            seen[name] = max(seen.get(name, -1), got.get(name, -1))
        status = got.get("status") or ""
        # the phase line marks the phase the session is in: any of the airborne ones under OFFBOARD (the replay
        # alone lasts 2 s, which a browser on loaded cores can spend on one redraw)
        if any(f"padding:0 3px'>{p}</b>" in status for p in ("settle", "replay", "hold")):
            seen["status_in_flight"] = status
        if "fly: completed" in status or "ABORTED" in status:  # the end: the page keeps its last picture
            seen["status_at_end"] = status
            seen["result"] = (driver.execute_script(PAGE_JS, [], "result") or {}).get("result") or ""
        time.sleep(0.05)  # the page itself updates every 400 ms (hil.view.page.UPDATE_MS)


@pytest.fixture(scope="module")
def viewed(tmp_path_factory):
    """Fly a 3 s kick with the live view open in Chromium; return what the page and the run directory show."""
    base = tmp_path_factory.mktemp("viewed")
    out = base / "run"
    trial = _short_trial(base / "short-kick.csv")
    (base / "roomy.toml").write_text(ROOMY)
    page: dict = {}
    stop = threading.Event()
    # the browser starts before the flight (its launch is the heaviest thing here) and loads the page once served
    with flight_slot(alone=True), chromium() as driver, held_instance() as n, \
            _fly(out, n, "--view-port", "0", "--profile", str(base / "roomy.toml"), speed=VIEWED_SPEED, trial=trial) as run:
        url = run.wait_line(r"live view at (http://127\.0\.0\.1:\d+/)", 60).group(1)
        watcher = threading.Thread(target=_watch_page, args=(driver, url, page, stop), daemon=True)
        watcher.start()
        code, stdout, stderr = run.finish(120)
        stop.set()
        watcher.join(30)
    return {"out": out, "code": code, "stderr": stderr, "page": page}


@pytest.fixture(scope="module")
def watched(tmp_path_factory):
    """Fly S3-T3 on zenoh mocap with mellinger feedforward (pid anticipates by position only); return the setpoints a zenoh subscriber saw."""
    from firmware_model.wire.zenoh_session import open_session

    out = tmp_path_factory.mktemp("watched") / "run"
    got: list = []
    profile = roomy_profile(out.parent)  # the subject is the setpoint key, not the failsafe
    with flight_slot(alone=True), held_instance() as n, \
            _fly(out, n, "--mocap", "zenoh", "--feedforward", "--controller", "mellinger", "--profile", profile,
                 "--lag-switch", "5") as run:  # a monitor that never switches: its wiring, on this flight
        line = run.wait_line(r"zenoh: host listens on (tcp/127\.0\.0\.1:\d+); .*(kickflight/cf\d+/setpoint)", 60)
        session = open_session(connect=[line.group(1)], scouting=False)
        sub = session.declare_subscriber(line.group(2), lambda s: got.append(json.loads(s.payload.to_bytes())))
        code, stdout, stderr = run.finish(120)
        sub.undeclare()
        session.close()
    return {"out": out, "code": code, "stderr": stderr, "setpoints": got, "key": line.group(2), "n": n}


def _mcap_counts(path) -> tuple[dict, set, dict]:
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        counts = {ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, ch in summary.channels.items()}
        encodings = {summary.schemas[ch.schema_id].encoding for ch in summary.channels.values()}
        first: dict = {}
        for _schema, channel, message in reader.iter_messages():
            first.setdefault(channel.topic, json.loads(message.data))
    return counts, encodings, first


def test_live_view_receives_reference_setpoints_and_vehicle_during_the_flight(viewed):
    page = viewed["page"]
    assert page.get("vehicle", -1) > 100, page  # 50 Hz telemetry over the whole session
    assert page.get("setpoint", -1) > 100, page
    if viewed["code"] != 0:  # only a timing failsafe of a starved machine may end it early, never a crash
        last = viewed["stderr"].strip().splitlines()[-1]
        assert "failsafe" in last or "left OFFBOARD" in last, viewed["stderr"][-2000:]
        if page.get("reference", -1) <= 45:
            pytest.skip(f"a loaded machine starved the flight before its replay ({last}); the page had {page}")
    assert page.get("reference", -1) > 45, page  # flight.csv rows (91), streamed during the replay
    status = page.get("status_in_flight", "")
    assert "heartbeat" in status and "ARMED" in status and "failsafe: none" in status, page


def test_live_view_follows_the_session_to_disarmed_and_shows_the_result_of_metrics_json(viewed):
    page = viewed["page"]
    if viewed["code"] != 0:
        pytest.skip(f"the viewed flight ended early ({viewed['stderr'].strip().splitlines()[-1]})")
    end = page.get("status_at_end", "")
    assert "padding:0 3px'>disarmed</b>" in end and "fly: completed" in end, page  # not "hold" after landing
    assert "battery 3.70 V" in end and "attitude roll" in end  # the model's [vehicle] battery_voltage, its attitude
    m = metrics(viewed["out"])
    result = page.get("result", "")
    assert f"{m['samples']} samples over {m['duration_s']:.2f} s" in result, result
    for axis in ("x", "z"):  # the panel's numbers are metrics.json's, as the page formats them
        assert f"{m['mse'][axis] * 1e3:.3f}</td>" in result and f"{m['dtw'][axis]:.3f}</td>" in result, result
        assert f"{m['lag_s'][axis]:+.3f}</td>" in result, result


def test_session_mcap_has_every_channel_with_counts_matching_the_run(viewed):
    out = viewed["out"]
    m = metrics(out)
    counts, encodings, first = _mcap_counts(out / "session.mcap")
    assert encodings == {"jsonschema"}
    assert counts["/flight"] == m["samples"]  # one per flight.csv row
    assert counts["/setpoint"] >= m["fly"]["setpoints_sent"]  # the replay's, plus the streamed hover points
    assert counts["/vehicle/local_position"] > counts["/vehicle/heartbeat"] * 20  # 50 Hz against 1 Hz
    assert counts["/session"] == 1 and counts["/events"] >= 12  # phases connect..hold, land..disarmed, the end
    assert counts["/mocap/state"] == 0  # --mocap internal
    assert first["/setpoint"]["vel"] is None and len(first["/setpoint"]["pos"]) == 3  # position mode


def test_session_mcap_restates_the_session_in_foxgloves_schemas(viewed):
    from foxglove_check import check_poses, read_session

    messages = read_session(viewed["out"] / "session.mcap")  # each Foxglove message valid against its schema
    counts = check_poses(messages)  # each pose: the numbers of its record, frame world
    ours = {topic: sum(1 for m in messages if m[0] == topic) for topic in ("/setpoint", "/events", "/mocap/state")}
    assert counts["/fence"] == counts["/reference"] == 1 and counts["/setpoint/pose"] == ours["/setpoint"]
    assert counts["/tf"] == counts["/vehicle/pose"] > 100 and "/mocap/pose" not in counts  # --mocap internal
    assert counts["/log"] >= ours["/events"] >= 9


def test_params_json_is_read_back_from_the_vehicle_before_arming(viewed):
    params = json.loads((viewed["out"] / "params.json").read_text())
    assert params["complete"] is True and params["count"] == len(params["params"]) > 50
    assert params["params"]["CF_CONTROLLER"] == 0  # pid
    assert params["params"]["CF_PID_XY_KP"] == params["defaults"]["CF_PID_XY_KP"]
    assert "all at their defaults" in (viewed["out"] / "report.md").read_text()


def test_setpoint_key_carries_every_setpoint_with_feedforward(watched):
    assert watched["code"] == 0, watched["stderr"][-2000:]
    sps = watched["setpoints"]
    m = metrics(watched["out"])
    assert watched["key"] == f"kickflight/cf{1 + watched['n']}/setpoint"
    assert len(sps) >= m["fly"]["setpoints_sent"], len(sps)  # the replay's, and hover points around it
    assert all(set(sp) == {"t", "pos", "vel", "acc"} and len(sp["pos"]) == 3 for sp in sps)
    ts = [sp["t"] for sp in sps]
    assert ts == sorted(ts)


def test_session_mcap_records_the_bridged_mocap(watched):
    counts, _, first = _mcap_counts(watched["out"] / "session.mcap")
    assert counts["/mocap/state"] > 100 * 9.31  # the bridge's 120 Hz state over the trial at least
    assert counts["/mocap/pose"] == counts["/mocap/state"]  # each restated for Foxglove (numbers: check_poses)
    from foxglove_check import check_poses, read_session

    assert check_poses(read_session(watched["out"] / "session.mcap"))["/mocap/pose"] == counts["/mocap/state"]
    assert len(first["/setpoint"]["acc"]) == 3


def test_lag_switch_monitor_runs_in_the_session_and_is_reported(watched):
    # the switch itself is tested against the vehicle core (test_fly_lag_switch.py); here: `hil fly` feeds the
    # monitor every sample, writes metrics.json lag_switch and shows it in report.md
    assert watched["code"] == 0, watched["stderr"][-2000:]
    ls = metrics(watched["out"])["lag_switch"]
    assert ls["threshold_s"] == 5.0 and ls["controller_at_end"] == "mellinger" and ls["switches"] == []
    assert ls["estimates"] >= 10 and ls["failed"] == []  # 9.31 s: a full 3 s window, then one every 0.5 s
    assert "lag_switch" in (watched["out"] / "report.md").read_text()
