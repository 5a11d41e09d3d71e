"""`hil fly --mocap zenoh`: the measured position from the mocap bridge, and the zenoh fabric of the children.

The host subscribes to ``kickflight/<vehicle>/state`` (the bridge's
Kalman-filtered state, CONTRACT.md), keeps the newest sample for flight.csv
(``latest``: measured = mocap when present), logs every sample to
telemetry.csv and hands it to the runtime monitor (mocap age, fence).

With ``--vehicle emulated`` the host also lays out the fabric its children
join, without any scouting (tests and CI never touch the
network): the host listens on tcp/127.0.0.1:P, the emulator listens on P+1
and connects to P, the bridge connects to both, a full mesh of three peers.
P = 17500 + 2 * (N mod 50) for instance N (BRIEF: fly ports 17500-17599).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import zenoh

    from hil.fly.telemetry import TelemetryWriter
    from hil.session.scheduler import SessionClock

import json
import math
import threading
import time
from pathlib import Path
from typing import Callable

from firmware_model.wire.frames import Vec3
from firmware_model.wire.ports import ports
from firmware_model.wire.zenoh_session import Endpoints, default_endpoints, loopback_config_text, open_session
from trajectories.errors import InputError

USABLE = ("tracking", "coasting")  # bridge statuses a flight may use (mocap_bridge.bridge)


def fabric_port(instance: int) -> int:
    """Return the host's zenoh listen port P for emulated instance N (``firmware_model.wire.ports``)."""
    return ports(instance).fabric_host


def write_configs(directory: Path, instance: int) -> dict[str, str]:
    """Write the zenoh configs of host, emulator and bridge into ``directory``; return their paths by role."""
    p = fabric_port(instance)
    host, emu = f"tcp/127.0.0.1:{p}", f"tcp/127.0.0.1:{p + 1}"
    texts = {
        "host": loopback_config_text(listen=[host]),
        "emulator": loopback_config_text(listen=[emu], connect=[host]),
        "bridge": loopback_config_text(connect=[host, emu]),
    }
    paths = {}
    for role, text in texts.items():
        path = directory / f"zenoh-{role}.json5"
        path.write_text(text, encoding="utf-8")
        paths[role] = str(path)
    return paths


class MocapFeed:
    """Subscribes to the bridge's filtered state; newest sample for `latest`, every sample to telemetry."""

    def __init__(self, zenoh_config: str | None, instance: int, telemetry: TelemetryWriter | None = None,
                 vehicle_name: str | None = None) -> None:
        self.key = f"kickflight/{vehicle_name or f'cf{1 + instance}'}/state"
        self.telemetry = telemetry
        self.clock: SessionClock | None = None  # hil.session.scheduler.SessionClock, set before the session starts
        self.listener: Callable[[float, Vec3], None] | None = None
        self._latest: tuple[float, Vec3, Vec3] | None = None  # (monotonic s, pos, vel)
        self._lock = threading.Lock()
        defaults: Endpoints = {} if zenoh_config else default_endpoints("host", instance)
        self._session = open_session(zenoh_config, **defaults)
        try:
            self._sub = self._session.declare_subscriber(self.key, self._on_sample)
        except Exception as exc:  # zenoh.ZError: a bad key or a closed session
            self._session.close()
            raise InputError(f"--mocap zenoh: cannot subscribe to {self.key}: {exc}") from None

    def _on_sample(self, sample: zenoh.Sample) -> None:
        wall = time.monotonic()
        try:
            doc = json.loads(sample.payload.to_bytes())
            pos = tuple(float(v) for v in doc["pos"])
            vel = tuple(float(v) for v in doc["vel"])
            t = float(doc["t"])
            status = str(doc.get("status", "tracking"))
        except (ValueError, KeyError, TypeError):
            return
        if len(pos) != 3 or len(vel) != 3 or not all(math.isfinite(v) for v in pos + vel):
            return
        if self.telemetry is not None:
            self.telemetry.mocap(wall, t, pos, vel)
        if status not in USABLE:
            return  # a lost track is no measurement: the monitor's mocap timeout sees the gap
        with self._lock:
            self._latest = (wall, pos, vel)
        if self.listener is not None:
            self.listener(wall, pos)

    @property
    def session(self) -> zenoh.Session:
        """The host's zenoh session (other host-side publishers share it: hil.fly.setpoint_pub)."""
        return self._session

    def latest(self) -> tuple[float, Vec3, Vec3 | None] | None:
        """Return (session time of the newest usable sample s, position m, velocity m/s), or None."""
        with self._lock:
            got = self._latest
        if got is None or self.clock is None:
            return None
        wall, pos, vel = got
        return self.clock.at(wall), pos, vel

    def close(self) -> None:
        """Undeclare the subscriber and close the zenoh session."""
        try:
            self._sub.undeclare()
        except Exception:  # zenoh.ZError on an already closed session: nothing left to release
            pass
        self._session.close()
