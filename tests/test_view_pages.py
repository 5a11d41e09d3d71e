"""Open pages of the live view cannot disturb a flight, and beyond MAX_PAGES they are refused with a page saying so.

The flight test compares, in one run, a flight without the view against the same flight, flown beside it, with
its view hammered by 20 HTTP clients (each request builds a page session on the server, as a tab or a reload does).
"""

from __future__ import annotations

import threading
import time
import urllib.request

import pytest
from fly_support import Running, hil, metrics
from instances import flight_slot, held_instance

CLIENTS = 20
TRIAL = "S3-T3"
# Both flights at 2x: the hammering lasts half as long (it cost 49 s of CPU over a real-time flight). The
# emulators run in lockstep with their hosts (firmware_model/px4/lockstep.py), so a host the hammering starves
# slows its flight instead of changing it, at any speed; what is measured is the view's effect on the session.
SPEED = "2"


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
