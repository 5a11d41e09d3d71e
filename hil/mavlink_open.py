"""Opening the host's pymavlink connection without its noise: tcp: vehicles that are not there, stdout prints.

pymavlink's tcp: transport retries a refused connection on its own, printing
"[Errno 111] Connection refused sleeping" on stdout each time, then raises a
bare OSError; the CLI's stdout is the user's (a summary table, nothing else).
So a tcp: vehicle is first probed here for a bounded time, as a udp: vehicle
is given a bounded time for its first heartbeat, and the connection is then
opened with pymavlink's stdout swallowed.
"""

from __future__ import annotations

import contextlib
import io
import socket
import time
from typing import Any

from firmware_model.wire import mavlink
from trajectories.errors import FlightAborted, InputError

TCP_CONNECT_S = 3.0  # s a tcp: vehicle has to accept the connection (well within the 15 s heartbeat wait of udp)


def await_tcp_listener(url: str, hostport: str, timeout_s: float = TCP_CONNECT_S) -> None:
    """Return once something accepts TCP connections at HOST:PORT; FlightAborted (one line) after ``timeout_s``.

    A vehicle that is not there is a flight that cannot start (exit 1, as a udp
    vehicle that never sends a heartbeat), not a malformed option; pymavlink
    itself would retry silently-but-for-stdout and then raise a bare OSError.
    """
    host, _, port = hostport.rpartition(":")
    if not port.isdigit():
        raise InputError(f"--vehicle {url}: expected tcp:HOST:PORT")
    deadline = time.monotonic() + timeout_s
    why = "no answer"
    while True:
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=0.5).close()
            return
        except OSError as exc:
            why = exc.strerror or str(exc)
        if time.monotonic() >= deadline:
            raise FlightAborted(f"--vehicle {url}: no vehicle accepts TCP connections there ({why.lower()}) "
                                f"within {timeout_s:g} s (is it running and listening on that port?)")
        time.sleep(0.25)


def open_quietly(url: str, device: str, baud: int) -> Any:
    """Return pymavlink's connection to ``device`` (a tcp: one probed first), printing nothing on stdout."""
    from pymavlink import mavutil

    if device.startswith("tcp:"):
        await_tcp_listener(url, device[len("tcp:"):])
    with contextlib.redirect_stdout(io.StringIO()):
        return mavutil.mavlink_connection(device, baud=baud, source_system=mavlink.GCS_SYSID,
                                          source_component=mavlink.GCS_COMPID, dialect="common", autoreconnect=True)


def refuse_shared_udp_port(url: str, hostport: str) -> None:
    """InputError if another process listens on this UDP port.

    pymavlink binds udpin sockets with SO_REUSEADDR, so a second host on the
    same port would silently share the vehicle's datagrams with the first
    (two sessions commanding one vehicle). A probe bound without it fails
    with EADDRINUSE while anyone else holds the port.
    """
    host, _, port = hostport.rpartition(":")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", int(port)))
    except OSError as exc:
        raise InputError(f"--vehicle {url}: UDP port {port} is already in use ({exc.strerror}): another hil fly, "
                         "MAVSDK or ground station listens there; use another --instance") from None
    except ValueError:
        raise InputError(f"--vehicle {url}: expected udpin:HOST:PORT") from None
    finally:
        probe.close()
