"""The live view of `hil fly --view` in a process of its own, fed the session's records through a pipe.

A Bokeh server inside `hil fly` shared the flight loop's interpreter: 20 open
pages starved it and the estimate failsafe landed the vehicle. Here the fly
process only puts each record on a bounded queue (``LiveView.record``, a
hil.fly.tap sink: no encoding in the caller's thread); a feeder thread writes
them as JSON lines to the view process's stdin; the view process (``main``,
run as ``python -m hil.view.live``) keeps them in its ViewModel and serves at
most ``server.MAX_PAGES`` pages. (Not niced: on a loaded machine a niced
view served its page too slowly to show the flight; the process boundary is
what keeps the pages off the flight loop.) Its stderr (Bokeh's and
tornado's logs, any traceback) goes to ``view.log`` in the run directory,
never to fly's terminal. A view that falls
``QUEUE_RECORDS`` behind (or died) loses records, counted in ``dropped``,
instead of holding the flight's memory: session.mcap has them all.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import selectors
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hil.stop_signal import StopSignal
from hil.view.model import ViewModel
from hil.view.server import ViewServer
from trajectories.errors import InputError

VIEW_LOG = "view.log"
READY_PREFIX = "view: ready "
READY_TIMEOUT_S = 60.0  # s: the view process imports Bokeh (about 1 s of CPU, more on a loaded machine)
STOP_GRACE_S = 5.0
LAST_DRAW_S = 3.0  # s the view waits, after the feed ended, for its open pages to draw the end (7 updates)
QUEUE_RECORDS = 200_000  # records the view may fall behind (about 15 min of a session) before some are dropped
BATCH_RECORDS = 500  # records per pipe write


class LiveView:
    """A hil.fly.tap sink feeding a live-view process on 127.0.0.1:``port``; ``url`` once started."""

    def __init__(self, port: int, log_path: Path) -> None:
        self.port = port
        self.log_path = Path(log_path)
        self.url = ""
        self.dropped = 0  # records the view did not get (it fell behind, or died)
        self.error: str | None = None  # why the feed stopped early (the view process died)
        self._queue: queue.Queue[tuple[str, int, dict[str, Any]] | None] = queue.Queue(QUEUE_RECORDS)
        self._closed = False
        self.proc: subprocess.Popen | None = None
        self._feeder = threading.Thread(target=self._feed, name="view-feed", daemon=True)

    def start(self) -> "LiveView":
        """Start the view process; return once it serves (InputError with its reason if it cannot)."""
        argv = [sys.executable, "-m", "hil.view.live", "--port", str(self.port)]
        with open(self.log_path, "w", encoding="utf-8") as log:
            self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log)
        line = self._first_line()
        if not line.startswith(READY_PREFIX):
            self._end_process()
            why = line.removeprefix("error: ") or f"the view process exited without a word (see {self.log_path})"
            raise InputError(why)
        self.url = line[len(READY_PREFIX):]
        self._feeder.start()
        return self

    def _first_line(self) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            if not sel.select(READY_TIMEOUT_S):
                return f"error: --view: the view process did not start within {READY_TIMEOUT_S:g} s"
        return self.proc.stdout.readline().decode("utf-8", "replace").strip()

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Queue one record for the view (never blocks; dropped and counted when the view is far behind)."""
        try:
            self._queue.put_nowait((topic, wall_ns, doc))
        except queue.Full:
            self.dropped += 1

    def _feed(self) -> None:
        assert self.proc is not None and self.proc.stdin is not None
        pipe = self.proc.stdin
        done = False
        while not done:
            batch = [self._queue.get()]
            while len(batch) < BATCH_RECORDS and batch[-1] is not None:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            done = batch[-1] is None
            lines = "".join(json.dumps(r, separators=(",", ":")) + "\n" for r in batch if r is not None)
            try:
                pipe.write(lines.encode())
                pipe.flush()
            except OSError as exc:  # the view process died: the flight goes on without it
                self.error = f"the live view stopped taking records ({exc.strerror or exc}; see {self.log_path})"
                break
        try:
            pipe.close()
        except OSError:
            pass

    def close(self) -> None:
        """End the feed once the queued records are written (the session is over); the pages stay served."""
        if not self._closed:
            self._closed = True
            self._queue.put(None)

    def stop(self) -> None:
        """End the feed, let the open pages draw its end, then end the view process (pages keep their last picture)."""
        self.close()
        if self._feeder.is_alive():
            self._feeder.join(timeout=STOP_GRACE_S)
        if self.proc is not None and self.error is None:
            try:  # the view ends itself once its pages have drawn the end of the feed (at most LAST_DRAW_S)
                self.proc.wait(timeout=LAST_DRAW_S + STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                pass
        self._end_process()

    def _end_process(self) -> None:
        proc = self.proc
        if proc is None or proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _read_records(model: Any, stream: Any) -> None:
    for line in stream:
        topic, wall_ns, doc = json.loads(line)
        model.record(topic, wall_ns, doc)


def main(argv: list[str] | None = None) -> int:
    """Serve the live view of the records read from stdin until SIGTERM or the fly process is gone."""

    parser = argparse.ArgumentParser(prog="python -m hil.view.live")
    parser.add_argument("--port", type=int, required=True)
    args = parser.parse_args(argv)
    parent = os.getppid()
    model = ViewModel(live=True)
    try:
        server = ViewServer(model, args.port).start()
    except InputError as exc:
        print(f"error: {exc}", flush=True)
        return 2
    done = StopSignal((signal.SIGTERM,)).install()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for fly, which lands first and then stops the view
    reader = threading.Thread(target=_read_records, args=(model, sys.stdin.buffer), name="view-records", daemon=True)
    reader.start()
    print(f"{READY_PREFIX}{server.url}", flush=True)
    while not done.wait(0.5):
        if os.getppid() != parent:  # fly was killed: nobody will stop this process
            break
        if not reader.is_alive():  # the feed ended (the session and its result are in): let the pages show it
            _await_last_draw(server, done)
            break
    server.stop()
    return 0


def _await_last_draw(server: ViewServer, done: StopSignal) -> None:
    """Return once every open page has drawn the whole feed (two updates after its end), or after LAST_DRAW_S."""
    start = server.drawn()
    deadline = time.monotonic() + LAST_DRAW_S
    while time.monotonic() < deadline and not done.wait(0.05):
        now = server.drawn()
        # two: the first update after the end reads everything, the second runs once the first's changes left
        if all(now.get(page, n + 2) >= n + 2 for page, n in start.items()):
            return


if __name__ == "__main__":
    sys.exit(main())
