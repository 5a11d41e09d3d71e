"""The emulated Crazyflie's CRTP face in a thread of the test process, so tests can look inside it."""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator

from firmware_model.crtp.server import CrtpConfig, CrtpServer

logging.getLogger("cflib").setLevel(logging.ERROR)


@contextlib.contextmanager
def crtp_server(instance: int, speed: float = 1.0, controller: str = "pid", **kw) -> Iterator[CrtpServer]:
    """Run ``hil emulate --face crtp`` in-process on ``instance``; yield the server (its vehicle is inspectable)."""
    server = CrtpServer(CrtpConfig(instance=instance, speed=speed, controller=controller, **kw))
    stop = threading.Event()
    result: dict[str, object] = {}

    def run() -> None:
        try:
            result["timing"] = server.run(stop.is_set)
        except BaseException as exc:  # surfaced by the caller
            result["error"] = exc

    th = threading.Thread(target=run, name="crtp-server", daemon=True)
    th.start()
    try:
        yield server
    finally:
        stop.set()
        th.join(10)
        server.close()
    if "error" in result:
        raise result["error"]  # type: ignore[misc]


def connect(uri: str, cache_dir: str):
    """Return an open SyncCrazyflie (unmodified cflib) on ``uri`` with its TOC cache in ``cache_dir``."""
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    scf = SyncCrazyflie(uri, cf=Crazyflie(rw_cache=cache_dir))
    scf.open_link()
    return scf
