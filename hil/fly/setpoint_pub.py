"""The ``kickflight/<vehicle>/setpoint`` zenoh key (docs/CONTRACT.md, "zenoh keys"): every setpoint `hil fly` sends.

A hil.fly.tap sink: each /setpoint record is put as UTF-8 JSON ``{"t": s, "pos":
[x, y, z]}`` (lab frame, z up, m; ``t`` the vehicle clock of the setpoint),
with ``"vel"`` and ``"acc"`` added when the setpoint carries feedforward.
It publishes on the host's zenoh session (the one the mocap feed opened), so
a zenoh client that reaches the host sees the setpoints next to the bridge's
``kickflight/<vehicle>/state`` and the raw ``mocap/<body>/pose``.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import zenoh

KEY = "kickflight/{vehicle}/setpoint"


def setpoint_key(vehicle: str) -> str:
    """Return the setpoint key of ``vehicle`` (e.g. cf1)."""
    return KEY.format(vehicle=vehicle)


def setpoint_payload(doc: dict[str, Any]) -> bytes:
    """Return the CONTRACT payload of a /setpoint record (vel/acc only when present)."""
    out = {"t": doc["t"], "pos": doc["pos"]}
    if doc.get("vel") is not None and doc.get("acc") is not None:
        out["vel"], out["acc"] = doc["vel"], doc["acc"]
    return json.dumps(out, separators=(",", ":")).encode()


class SetpointPublisher:
    """Puts every /setpoint record on ``kickflight/<vehicle>/setpoint`` through ``session`` (zenoh.Session)."""

    def __init__(self, session: zenoh.Session, vehicle: str) -> None:
        self.key = setpoint_key(vehicle)
        self._pub: zenoh.Publisher | None = session.declare_publisher(self.key)
        self.published = 0

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Publish a /setpoint record; other topics are not this key's."""
        if topic != "/setpoint" or self._pub is None:
            return
        self._pub.put(setpoint_payload(doc))
        self.published += 1

    def close(self) -> None:
        """Undeclare the publisher (the session belongs to the mocap feed)."""
        if self._pub is not None:
            try:
                self._pub.undeclare()
            except Exception:  # zenoh.ZError: the session closed first; nothing left to release
                pass
            self._pub = None
