"""The view's Bokeh server: 127.0.0.1:P in a background thread (`fly --view`), or in the foreground (`hil view`).

Only loopback is served (a lab network should not see a flight's controls'
state by accident); another machine reaches it through an SSH tunnel. Port
0 picks a free one. The page lives at ``http://127.0.0.1:P/``.

At most ``MAX_PAGES`` pages are live at once: each one costs the server a
document to build and update, so beyond that a request gets a short page
saying so (a closed tab frees its place within about
``UNUSED_SESSION_MS``). During a flight the server runs in a process of its
own (``hil.view.live``), so no number of pages can slow the flight loop.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.rundir.directory import FLIGHT_CSV, METRICS_JSON, read_flight_csv, read_metrics_json
from hil.rundir.mcap_log import SCHEMAS, read_records
from hil.view.model import RESULT_TOPIC, ViewModel, result_doc
from hil.view.page import Page
from safety.profile import load_profile
from trajectories.errors import InputError

if TYPE_CHECKING:
    from hil.rundir.directory import Metrics
    from hil.scoring.metrics import Flight

HOST = "127.0.0.1"
DEFAULT_PORT = 5006  # Bokeh's own default
MAX_PAGES = 8  # live pages at once (tabs, reloads); more get REFUSED_TEXT
UNUSED_SESSION_MS = 10_000  # ms a page session outlives its websocket (Bokeh: 15 s); covers a slow first load
REFUSED_TITLE = "kickflight live view: {n} pages already open (at most {max})"  # the title: what plain HTTP sees
REFUSED_TEXT = REFUSED_TITLE + ". Close one and reload; `hil view DIR` replays the whole session afterwards."


def _free(port: int) -> int:
    """Return ``port`` if it can be bound on loopback (a free one for 0); InputError naming it if busy."""
    if not 0 <= port <= 65535:
        raise InputError(f"--view-port {port}: must be within 0..65535 (0: any free port)")
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    # as tornado binds the server's socket (tornado.netutil.bind_sockets): connections of a view stopped a moment
    # ago, left in TIME_WAIT, do not keep the port from a new one
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        s.bind((HOST, port))
        return s.getsockname()[1]
    except OSError as exc:
        raise InputError(f"--view-port {port}: cannot serve the view there ({exc.strerror}); "
                         "pick another port, or 0 for any free one") from None
    finally:
        s.close()


def _quiet() -> None:
    # Bokeh and tornado log every page load and websocket at INFO on the root logger: keep our stdout ours
    for name in ("bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.WARNING)


class ViewServer:
    """Serves ``model`` on http://127.0.0.1:port/ from a daemon thread until ``stop``."""

    def __init__(self, model: ViewModel, port: int = DEFAULT_PORT, max_pages: int = MAX_PAGES) -> None:
        self.model = model
        self.max_pages = max_pages
        self.pages = 0  # live page sessions (the server's IO loop thread alone changes it)
        self.refused = 0  # requests turned away since the start
        self.port = _free(port)
        self.url = f"http://{HOST}:{self.port}/"
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._loop: Any = None
        self._server: Any = None
        self._thread = threading.Thread(target=self._run, name="view-server", daemon=True)
        self._open: set[Page] = set()  # the open pages (the server's IO loop thread alone changes it)

    def start(self) -> "ViewServer":
        """Start serving; return once the port listens (InputError if it could not)."""
        try:
            import bokeh  # noqa: F401
        except ImportError:
            raise InputError("--view: needs Bokeh, the optional 'view' extra: pip install 'kickflight[view]'") from None
        _quiet()
        import bokeh.plotting  # noqa: F401  (imported here, before the flight: a first import takes ~1 s of CPU)
        import bokeh.server.server  # noqa: F401

        self._thread.start()
        self._ready.wait(30.0)
        if self._error is not None or self._server is None:
            raise InputError(f"--view-port {self.port}: the view server did not start: {self._error}")
        return self

    def _app(self) -> Any:
        from bokeh.application import Application  # lazy: bokeh (~3 s to import), only when this runs

        # lazy: bokeh (~3 s to import), only when this runs
        from bokeh.application.handlers.function import FunctionHandler

        return Application(FunctionHandler(self._page))

    def _page(self, doc: Any) -> None:
        """Build one page's document, or the refusal when MAX_PAGES are live (called on the server's loop)."""
        # lazy: bokeh (~3 s to import), only when this runs; Div from the module bokeh's stubs define it in
        from bokeh.models.widgets import Div

        if self.pages >= self.max_pages:
            self.refused += 1
            doc.add_root(Div(text=REFUSED_TEXT.format(n=self.pages, max=self.max_pages), name="refused"))
            doc.title = REFUSED_TITLE.format(n=self.pages, max=self.max_pages)
            return
        self.pages += 1
        page = Page(doc, self.model)
        self._open.add(page)

        def gone(_context: Any) -> None:
            self.pages -= 1
            self._open.discard(page)

        doc.on_session_destroyed(gone)

    def drawn(self) -> dict[Page, int]:
        """Return how many updates each open page has drawn so far."""
        return {page: page.updates for page in list(self._open)}

    def _run(self) -> None:
        from bokeh.server.server import Server  # lazy: bokeh (~3 s to import), only when this runs
        from tornado.ioloop import IOLoop  # lazy: tornado (bokeh's server), only when this runs

        asyncio.set_event_loop(asyncio.new_event_loop())
        try:
            self._loop = IOLoop.current()
            origins = [f"{HOST}:{self.port}", f"localhost:{self.port}"]
            self._server = Server({"/": self._app()}, io_loop=self._loop, port=self.port, address=HOST,
                                  allow_websocket_origin=origins,
                                  unused_session_lifetime_milliseconds=UNUSED_SESSION_MS,
                                  check_unused_sessions_milliseconds=UNUSED_SESSION_MS // 2)
            self._server.start()
        except BaseException as exc:  # the port was taken between the probe and the bind
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self._loop.start()

    def stop(self) -> None:
        """Stop the server and its thread (pages keep what they show)."""
        if self._loop is None or not self._thread.is_alive():
            return

        def shutdown() -> None:
            self._server.stop()
            self._loop.stop()

        self._loop.add_callback(shutdown)
        self._thread.join(timeout=5.0)


def load_run(directory: str | Path) -> ViewModel:
    """Return a replay ViewModel of a run directory: session.mcap when there is one, else flight.csv."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: no such run directory")
    model = ViewModel(live=False)
    mcap = directory / "session.mcap"
    if mcap.exists():
        for topic, wall, doc in read_records(mcap):
            if topic in SCHEMAS:  # the view reads our records; the Foxglove channels restate them for Foxglove
                model.record(topic, wall, doc)
        if model.count("/session"):
            if (directory / METRICS_JSON).exists():  # the result, as fly gave it to its live view
                model.record(RESULT_TOPIC, model.now_ns(), result_doc(read_metrics_json(directory / METRICS_JSON)))
            return model
    if not (directory / FLIGHT_CSV).exists():
        raise InputError(f"{directory}: neither session.mcap nor flight.csv: not a run directory")
    flight = read_flight_csv(directory / FLIGHT_CSV)
    m = read_metrics_json(directory / METRICS_JSON)
    _replay_flight_csv(model, flight, m)
    model.record(RESULT_TOPIC, model.now_ns(), result_doc(m))
    return model


def _replay_flight_csv(model: ViewModel, flight: Flight, metrics: Metrics) -> None:
    """Fill ``model`` from flight.csv (simulate/campaign runs): the reference and the measured path."""
    fence = load_profile(None).fence  # a run directory of simulate does not keep its profile's fence
    ref = [[float(t), *map(float, p)] for t, p in zip(flight.t, flight.ref, strict=True)]
    model.record("/session", 0, {"trajectory": metrics.trajectory, "controller": metrics.controller,
                                 "mode": metrics.mode, "vehicle": metrics.vehicle,
                                 "fence": {"min": list(fence.min), "max": list(fence.max), "margin": fence.margin},
                                 "reference": ref})
    for k in range(flight.n):
        ns = int(float(flight.t[k]) * 1e9)
        t = float(flight.t[k])
        model.record("/flight", ns, {"t": t, "t_session": t, "ref": flight.ref[k].tolist(),
                                     "meas": flight.meas[k].tolist()})
        model.record("/vehicle/local_position", ns, {"t": t, "pos": flight.meas[k].tolist(), "vel": [0, 0, 0]})
