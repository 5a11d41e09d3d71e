"""The live view: what its page shows (in-process, from the feed), and open pages that cannot disturb a flight.

The in-process tests feed the view what a session feeds it: the emulated vehicle's own telemetry encoding
(firmware_model.px4.telemetry) parsed by pymavlink and observed by the tap, fly's event lines, a run directory's
metrics.json; they read the page's Bokeh models as the browser gets them. Beyond MAX_PAGES pages are refused with
a page saying so. The flight test compares, in one run, a flight without the view against the same flight, flown
beside it, with its view hammered by 20 HTTP clients (each request builds a page session on the server, as a tab
or a reload does).
"""

from __future__ import annotations

import json
import math
import threading
import time
import urllib.request
from types import SimpleNamespace

import pytest
from fly_support import Running, hil, metrics
from instances import flight_slot, held_instance

CLIENTS = 20
TRIAL = "S3-T3"
# Both flights at 2x: the hammering lasts half as long (it cost 49 s of CPU over a real-time flight). The
# emulators run in lockstep with their hosts (firmware_model/px4/lockstep.py), so a host the hammering starves
# slows its flight instead of changing it, at any speed; what is measured is the view's effect on the session.
SPEED = "2"


FENCE = {"min": [-1, -1, 0], "max": [1, 1, 2], "margin": 0.1}


def _get(url: str) -> str:
    with urllib.request.urlopen(url, timeout=20) as resp:
        return resp.read().decode()


@pytest.mark.integration
def test_pages_beyond_the_limit_are_refused_and_a_closed_one_frees_its_place():
    pytest.importorskip("bokeh")
    from bokeh.client import pull_session

    from hil.view.model import ViewModel
    from hil.view.server import UNUSED_SESSION_MS, ViewServer

    model = ViewModel(live=False)
    model.record("/session", 1, {"trajectory": "S3-T3", "controller": "pid", "mode": "position", "vehicle": "emulated",
                                 "fence": {"min": [-1, -1, 0], "max": [1, 1, 2], "margin": 0.1}, "reference": []})
    server = ViewServer(model, 0, max_pages=2).start()
    try:
        pages = [pull_session(url=server.url) for _ in range(2)]  # websocket clients, as open tabs are
        assert [p.document.get_model_by_name("vehicle") is not None for p in pages] == [True, True]
        third = pull_session(url=server.url)
        assert third.document.title == "kickflight live view: 2 pages already open (at most 2)"
        assert "Close one and reload" in third.document.get_model_by_name("refused").text
        assert "<title>kickflight live view: 2 pages already open (at most 2)</title>" in _get(server.url)
        assert server.refused == 2 and server.pages == 2
        pages[0].close()
        third.close()
        deadline = time.monotonic() + 10 * UNUSED_SESSION_MS / 1000
        while server.pages > 1 and time.monotonic() < deadline:  # the closed tab's session expires
            time.sleep(0.1)
        again = pull_session(url=server.url)
        assert again.document.get_model_by_name("vehicle") is not None and server.pages == 2
        again.close()
        pages[1].close()
    finally:
        server.stop()


def _hammer(url: str, stop: threading.Event, served: list) -> None:
    while not stop.is_set():
        try:
            served.append("pages already open" not in _get(url))
        except OSError:  # a request queued behind the others past its timeout: the next one goes on
            time.sleep(0.1)


def _flight(out, n: int, *extra: str) -> Running:
    return Running(hil("fly", TRIAL, "--vehicle", "emulated", "--instance", str(n), "--speed", SPEED,
                       "--out", str(out), *extra))


@pytest.mark.integration
@pytest.mark.slow
def test_twenty_open_pages_leave_the_flight_as_it_is_without_them(tmp_path):
    pytest.importorskip("bokeh")
    served: list[bool] = []
    stop = threading.Event()
    # the flight without the view flies beside the viewed one, on an instance of its own: both see the same
    # machine (the pages' load, the other worker's tests), so neither needs the machine to itself
    with flight_slot(alone=False), held_instance() as n_alone, held_instance() as n_viewed:
        with _flight(tmp_path / "alone", n_alone) as bare, \
                _flight(tmp_path / "viewed", n_viewed, "--view-port", "0") as run:
            url = run.wait_line(r"live view at (http://127\.0\.0\.1:\d+/)", 90).group(1)
            clients = [threading.Thread(target=_hammer, args=(url, stop, served), daemon=True) for _ in range(CLIENTS)]
            for c in clients:
                c.start()
            run.wait_line(r"fly: hold", 180)
            stop.set()
            viewed = run.finish(180)
            alone = bare.finish(180)
    for c in clients:
        c.join(30)
    assert alone[0] == 0, alone[2][-2000:]
    assert viewed[0] == 0, viewed[2][-3000:]  # before: the estimate failsafe landed it (old view in fly's process)
    assert "Traceback" not in viewed[2] and "tornado" not in viewed[2] and "bokeh" not in viewed[2].lower()
    assert (tmp_path / "viewed" / "view.log").exists()
    assert any(served), "no page was served at all"
    m_alone, m_viewed = metrics(tmp_path / "alone"), metrics(tmp_path / "viewed")
    assert m_viewed["safety"]["failsafe"] is None and m_viewed["samples"] == m_alone["samples"]
    for axis in ("x", "z"):
        assert m_viewed["mse"][axis] <= 1.5 * m_alone["mse"][axis] + 5e-6, (m_alone["mse"], m_viewed["mse"])


class _Client:
    """The two hooks hil.fly.tap.Tap.attach takes from hil.vehicle.client.MavlinkClient."""

    def add_listener(self, fn):
        self.received = fn

    def add_send_listener(self, fn):
        self.sent = fn


def _vehicle_says(snap, *msgids) -> list:
    """Return the messages the emulated vehicle sends for ``snap``, as the host's pymavlink parses them."""
    from pymavlink.dialects.v20 import common as mavlink2

    from firmware_model.px4 import telemetry

    wire = SimpleNamespace(data=bytearray())
    wire.write = wire.data.extend
    vehicle = mavlink2.MAVLink(wire, srcSystem=1, srcComponent=1)
    for msgid in msgids:
        telemetry.send(vehicle, msgid, snap)
    return mavlink2.MAVLink(None).parse_buffer(bytes(wire.data)) or []


def _snapshot(quat, battery_mv: int):
    from firmware_model.px4 import telemetry
    from firmware_model.wire.px4 import Px4Mode

    est = SimpleNamespace(pos=(0.1, 0.0, 1.0), vel=(0.0, 0.0, 0.0), quat=quat, omega=(0.0, 0.0, 0.0))
    snap = telemetry.Snapshot(12.5, est, True, True, Px4Mode.OFFBOARD, 2, (0.0, 0.0, 0.0), 0.1)
    snap.battery_mv = battery_mv
    return snap


@pytest.mark.unit
def test_feed_carries_the_vehicles_attitude_and_battery_to_the_page():
    pytest.importorskip("bokeh")
    from bokeh.document import Document
    from pymavlink.dialects.v20 import common as mavlink2

    from hil.fly.tap import Tap
    from hil.view.model import ViewModel
    from hil.view.page import Page

    model = ViewModel(live=True)
    tap, client = Tap([model]), _Client()
    tap.attach(client)
    cr, sr, cy, sy = math.cos(math.radians(4)), math.sin(math.radians(4)), math.cos(math.radians(15)), \
        math.sin(math.radians(15))
    quat = (cy * cr, cy * sr, sy * sr, sy * cr)  # z-up: 30 deg of heading, then 8 deg of roll about body x
    msgs = _vehicle_says(_snapshot(quat, 3712), mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                         mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_SYS_STATUS)
    for msg in msgs:
        client.received(msg, time.monotonic())
    att = next(m for m in msgs if m.get_type() == "ATTITUDE")  # the vehicle's own roll/pitch/yaw (NED, FRD)
    s = model.status()
    roll, pitch, yaw = s.attitude_deg
    assert roll == pytest.approx(8.0, abs=1e-3) and yaw == pytest.approx(30.0, abs=1e-3)
    assert roll == pytest.approx(math.degrees(att.roll), abs=1e-3)  # the lab frame (z up, FLU): roll as NED's,
    assert pitch == pytest.approx(-math.degrees(att.pitch), abs=1e-3)  # pitch about y (left) = - about right,
    assert yaw == pytest.approx(90.0 - math.degrees(att.yaw), abs=1e-3)  # from x to y = 90 deg - from north (y)
    assert s.battery_v == 3.712 and s.battery_remaining is None  # the emulator sends battery_remaining -1
    page = Page(Document(), model)
    assert "battery 3.71 V, remaining not reported" in page.status.text
    assert "roll +8.0&deg;, pitch +0.0&deg;, yaw +30.0&deg;" in page.status.text
    assert page.attitude.data["roll"] == [pytest.approx(8.0, abs=1e-3)]  # the attitude figure's source
    wire = mavlink2.MAVLink(None)  # a vehicle that reports its charge (PX4 does): the percentage reaches the page
    got = wire.parse_buffer(wire.sys_status_encode(0, 0, 0, 0, 11100, -1, 57, 0, 0, 0, 0, 0, 0).pack(wire))
    client.received(got[0], time.monotonic())
    page.update()
    assert "battery 11.10 V, remaining 57 %" in page.status.text


def _kicking_session(model, seconds: float = 30.0) -> None:
    """Record a session: hover at 1 m, then a 2 cm kick in z every second from 20 s on (50 Hz telemetry)."""
    model.record("/session", 1, {"trajectory": "S2-T4", "controller": "pid", "mode": "position",
                                 "vehicle": "emulated", "fence": FENCE, "reference": [],
                                 "phases": ["connect", "replay", "hold", "land", "landed", "disarmed"]})
    for k in range(int(seconds * 50) + 1):
        t = k / 50
        z = min(t, 1.0) + (0.02 * math.sin(2 * math.pi * t) if t >= 20 else 0.0)
        model.record("/vehicle/local_position", int(t * 1e9), {"t": t, "pos": [0.0, 0.0, z], "vel": [0, 0, 0]})
        model.record("/vehicle/attitude", int(t * 1e9), {"t": t, "q": [1.0, 0.0, 0.0, 0.0]})


@pytest.mark.unit
def test_the_window_control_changes_what_the_time_figures_show():
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hil.view.model import ViewModel
    from hil.view.page import WINDOW_S, Page

    model = ViewModel(live=False)
    _kicking_session(model)
    page = Page(Document(), model)
    z = page.axis_figs[2]
    assert page.window.value == WINDOW_S == 10
    assert (page.window_range.start, page.window_range.end) == pytest.approx((20.0, 30.0))
    assert 0.97 < z.y_range.start < 0.98 and 1.02 < z.y_range.end < 1.03  # the kicks fill the height
    page.window.value = 0  # as the page's spinner does: the whole run, takeoff from the floor included
    assert (page.window_range.start, page.window_range.end) == pytest.approx((0.0, 30.0))
    assert z.y_range.start < 0.0 and z.y_range.end > 1.02
    page.window.value = 5
    assert (page.window_range.start, page.window_range.end) == pytest.approx((25.0, 30.0))
    assert len(page.whole_vehicle.data["t"]) == len(page.sources["vehicle"].data["t"]) // 5 + 1  # decimated
    for k in range(1, 101):  # two more seconds arrive: a live window follows them
        t = 30 + k / 50
        model.record("/vehicle/local_position", int(t * 1e9), {"t": t, "pos": [0, 0, 1.0], "vel": [0, 0, 0]})
    page.update()
    assert (page.window_range.start, page.window_range.end) == pytest.approx((27.0, 32.0))


@pytest.mark.unit
def test_the_phase_line_follows_landing_to_disarmed_and_a_replay_says_replay():
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hil.fly.outputs import FlyOutputs
    from hil.fly.tap import Tap
    from hil.view.model import ViewModel
    from hil.view.page import Page

    model = ViewModel(live=True)
    _kicking_session(model, 2.0)
    outputs = FlyOutputs(Tap([model]), say=lambda line: None)
    page = Page(Document(), model)
    # fly's own lines (hil.session.session._phase, hil.session.landing.Landing.land)
    for line, phase in (("fly: hold (host +13.91 s, vehicle time 27.80 s)", "hold"),
                        ("fly: land (vehicle time 28.81 s)", "land"), ("fly: landed (vehicle time 32.00 s)", "landed"),
                        ("fly: disarmed (vehicle time 34.04 s)", "disarmed")):
        outputs.log(line)
        page.update()
        assert f"padding:0 3px'>{phase}</b>" in page.status.text  # the current phase, marked
        assert model.status().phase_name == phase
    assert "<s style='color:#aaa'>connect</s>" in page.status.text  # a phase this session skipped
    model.record("/vehicle/heartbeat", time.time_ns() - 5 * 10**9, {"mode": "LAND", "armed": False, "system_status": 3})
    outputs.close(SimpleNamespace(completed=True))
    page.update()
    assert "fly: completed" in page.status.text and "link: closed at the end of the session" in page.status.text
    assert "color:red" not in page.status.text  # an ended session's old heartbeat is no fault
    replay = ViewModel(live=False)
    _kicking_session(replay, 1.0)
    text = Page(Document(), replay).status.text
    assert "link: <b>replay</b>" in text and "heartbeat" not in text and "color:red" not in text


@pytest.mark.unit
def test_the_result_panel_shows_metrics_json_live_and_in_a_replay(tmp_path):
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hil.fly.outputs import FlyOutputs
    from hil.fly.tap import Tap
    from hil.rundir.directory import read_metrics_json
    from hil.view.model import ViewModel
    from hil.view.page import Page
    from hil.view.server import load_run

    run = tmp_path / "run"
    run.mkdir()
    (run / "flight.csv").write_text("t,ref_x,ref_y,ref_z,x,y,z\n" + "".join(
        f"{k / 30:.6f},{0.01 * k:.6f},0,1,{0.01 * k - 0.002:.6f},0,1.001\n" for k in range(40)))
    metrics = {"trajectory": "S2-T4", "controller": "pid", "mode": "position", "vehicle": "emulated",
               "mse": {"x": 6.87656535e-4, "z": 1.5898777e-4}, "dtw": {"x": 1.881842, "z": 1.173952},
               "samples": 308, "duration_s": 10.243577, "lag_s": {"x": 0.6088624, "z": 0.3999829},
               "setpoint_rate_hz": 29.97, "send_jitter_ms": {"p50": 0.1, "p99": 0.5, "max": 1.0},
               "safety": {"clamped": 0, "breaches": 0, "failsafe": None}, "fly": {"result": "completed"}}
    (run / "metrics.json").write_text(json.dumps(metrics))
    live = ViewModel(live=True)
    _kicking_session(live, 1.0)
    page = Page(Document(), live)
    assert "when the session has ended" in page.result.text
    outputs = FlyOutputs(Tap([live]), say=lambda line: None)
    outputs.view = live  # in the place of hil.view.live.LiveView: the same record, without its pipe
    outputs.show_result(read_metrics_json(run / "metrics.json"))  # what fly does once metrics.json is written
    page.update()
    replayed = Page(Document(), load_run(run)).result.text  # `hil view DIR`: the same panel from metrics.json
    for text in (page.result.text, replayed):
        assert "result: completed</b>, 308 samples over 10.24 s" in text
        for axis in ("x", "z"):
            row = (f"<td>{axis}</td><td style='padding:0 8px;text-align:right'>{metrics['mse'][axis] * 1e3:.3f}</td>"
                   f"<td style='padding:0 8px;text-align:right'>{metrics['dtw'][axis]:.3f}</td>"
                   f"<td style='padding:0 8px;text-align:right'>{metrics['lag_s'][axis]:+.3f}</td>")
            assert row in text, text
    assert "0.688" in replayed and "1.882" in replayed and "+0.609" in replayed  # the numbers, as a person reads them


@pytest.mark.integration
def test_a_port_whose_last_view_just_stopped_is_free_again():
    import socket

    from hil.view.server import _free

    server = socket.create_server(("127.0.0.1", 0))  # a view's server socket, as tornado binds it
    port = server.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = server.accept()
    conn.close()  # the server closes first: its side of the connection waits in TIME_WAIT
    server.close()
    client.close()
    assert _free(port) == port  # before: "cannot serve the view there (Address already in use)" for a minute


@pytest.mark.unit
def test_a_live_session_shows_its_ankle_samples_protocol_kicks_and_rewards():
    pytest.importorskip("bokeh")
    from bokeh.document import Document

    from hil.view.model import ViewModel
    from hil.view.page import Page

    model = ViewModel(live=False)
    _kicking_session(model, 3.0)
    # the records hil.live.session.LiveSession emits (their schemas: hil.rundir.mcap_log.SCHEMAS)
    model.record("/live/phase", 1, {"t": 0.5, "phase": "acquisition", "rule": "reward", "duration_s": 360.0,
                                    "amplitude_m": 0.03})
    for k in range(30):
        accepted = k != 7
        model.record("/pose", 2 + k, {"t": 100 + k / 30, "t_session": 1.0 + k / 30 if accepted else None, "frame": k,
                                      "m": [0.1, 0.2], "confidence": 0.9 if accepted else 0.1, "accepted": accepted,
                                      "reason": None if accepted else "confidence",
                                      "lab": [0.01 * k, 0.0, 1.0], "target": [0.01 * k, 0.0, 1.0]})
    for outcome in ("flown", "flown", "lowered"):
        model.record("/kick", 40, {"t": 1.5, "onset_s": 100.2, "detected_s": 100.3, "amplitude_m": 0.05,
                                   "speed": 0.4, "phase": "acquisition"})
        model.record("/reward", 41, {"t": 1.5, "start": 1.5, "height_m": 0.05, "asked_m": 0.05, "outcome": outcome,
                                     "phase": "acquisition"})
    page = Page(Document(), model)
    pose = page.sources["pose"].data
    assert len(pose["t"]) == 29 and pose["x"][-1] == pytest.approx(0.29)  # the rejected sample is not drawn
    assert "protocol: <b>acquisition (reward)</b>; kicks 3; rewards 2 flown, 1 lowered" in page.status.text
    # the phase line names the protocol's phases in place of the replay (hil.live.run._session_phases)
    from hil.fly.outputs import FlyOutputs
    from hil.fly.tap import Tap
    from hil.live.protocol import Phase
    from hil.live.rules import RuleName
    from hil.live.run import _session_phases

    phases = _session_phases((Phase("baseline", 180.0, RuleName.NONE), Phase("acquisition", 360.0, RuleName.REWARD)))
    assert phases[phases.index("settle") + 1:phases.index("hold")] == ("baseline", "acquisition")
    live = ViewModel(live=True)
    live.record("/session", 1, {"trajectory": "infant1/ankle_left", "controller": "mellinger", "mode": "live protocol",
                                "vehicle": "emulated", "fence": FENCE, "reference": [], "phases": list(phases)})
    outputs = FlyOutputs(Tap([live]), say=lambda line: None)
    outputs.phases = phases
    live_page = Page(Document(), live)
    outputs.log("fly: live: acquisition (reward) (host +17.05 s, vehicle time 17.05 s)")
    live_page.update()
    assert "padding:0 3px'>acquisition</b>" in live_page.status.text
    plain = ViewModel(live=False)  # a `hil fly` session has no protocol line
    _kicking_session(plain, 1.0)
    assert "protocol:" not in Page(Document(), plain).status.text
