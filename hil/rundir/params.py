"""params.json of a run directory: every vehicle and controller parameter in force, and their defaults.

    {"source": "...", "complete": true, "params": {NAME: value}, "defaults": {NAME: value}}

- ``fly``: read back from the vehicle before arming (PARAM_REQUEST_LIST, the
  PARAM protocol as QGroundControl and MAVSDK use it; missing indices asked
  again one by one with PARAM_REQUEST_READ). INT32 values are decoded from
  PX4's bytewise encoding. ``defaults`` are the emulated vehicle's own
  (its parameter table as `hil emulate` boots it), so a gain changed over
  MAVLink shows up, on the emulator and on a Crazyflie-PX4 alike.
- ``simulate``/``campaign``: the gains the in-process flight stack ran with
  (``CF_*``, the MAVLink names) and the Crazyflie model (``model.*``, SI
  units, after the profile's [vehicle] overrides).

``differences`` is what `hil report` prints: the parameters whose value is
not the default.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

from firmware_model.crazyflie.params import crazyflie2
from firmware_model.px4.params import decode

if TYPE_CHECKING:
    from firmware_model.crazyflie.params import CrazyflieParams
    from firmware_model.wire.mavlink import MavMessage
    from hil.vehicle.client import MavlinkClient

from trajectories.files import MAX_RUN_FILE_BYTES, read_input_json

PARAMS_JSON = "params.json"
LIST_TIMEOUT_S = 10.0  # s wall for a whole PARAM_REQUEST_LIST (PX4 lists ~1000 params in 2-5 s over UDP)
QUIET_S = 0.5  # s without a new PARAM_VALUE before missing indices are asked for one by one
REL_TOL = 1e-6


def model_params(vehicle_params: CrazyflieParams) -> dict[str, float]:
    """Return the Crazyflie model (firmware_model.crazyflie.params.CrazyflieParams) as ``model.<field>``."""
    # numbers only: the firmware release (a tag) is simulate_record's "firmware"
    return {f"model.{k}": float(v) for k, v in dataclasses.asdict(vehicle_params).items() if k != "firmware"}


def gain_defaults(controller: str | None = None) -> dict[str, float]:
    """Return the firmware default of every gain (of ``controller``, or of all controllers)."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.crazyflie.controllers import CONTROLLERS

    out: dict[str, float] = {}
    for name, spec in CONTROLLERS.items():
        if controller is None or name == controller:
            for g in spec.gains:
                out.setdefault(g.name, float(g.default))
    return out


def emulator_defaults(controller: str, sysid: int) -> dict[str, float]:
    """Return the parameter table of a freshly booted `hil emulate` (its own table: a socket-free core)."""
    # lazy: loads numba, which this module does not need at import
    from firmware_model.px4.core import CoreConfig, VehicleCore

    table = VehicleCore(CoreConfig(sysid=sysid, controller=controller)).params
    params = [table.by_index(i) for i in range(len(table))]
    return {p.name: float(p.value) for p in params if p is not None}


def simulate_record(vehicle_params: CrazyflieParams, controller: str,
                    gains: Mapping[str, float] | None = None) -> dict[str, Any]:
    """Return params.json of an in-process run: its controller's gains and the vehicle model."""
    defaults = {**gain_defaults(controller), **model_params(crazyflie2())}
    params = {**gain_defaults(controller), **dict(gains or {}), **model_params(vehicle_params)}
    return {"source": f"in-process flight stack ({controller})", "complete": True, "params": params,
            "defaults": defaults, "firmware": vehicle_params.firmware}


def differences(record: Mapping[str, Any]) -> list[tuple[str, float, float]]:
    """Return (name, value, default) of every parameter with a known default that it is not at."""
    defaults = record.get("defaults") or {}
    out = []
    for name, value in sorted((record.get("params") or {}).items()):
        d = defaults.get(name)
        if d is not None and abs(float(value) - float(d)) > REL_TOL * max(1.0, abs(float(d))):
            out.append((name, float(value), float(d)))
    return out


def write_params(directory: str | Path, record: Mapping[str, Any]) -> Path:
    """Write params.json into ``directory`` (via a temporary file and a rename: readers see all or nothing)."""
    path = Path(directory) / PARAMS_JSON
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(dict(record), indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError:  # a full disk: no temporary file is left behind
        tmp.unlink(missing_ok=True)
        raise
    return path


def read_params(directory: str | Path) -> dict[str, Any] | None:
    """Return params.json of a run directory, or None when it has none (or it is not a JSON object).

    A params.json that is not a regular file, or too large, is an InputError naming it (exit 2).
    """
    path = Path(directory) / PARAMS_JSON
    if not path.exists():
        return None
    data = read_input_json(path, "params.json of a run directory", MAX_RUN_FILE_BYTES)
    return data if isinstance(data, dict) else None


class ParamReadback:
    """Collects the vehicle's PARAM_VALUEs from a MavlinkClient's receive thread; ``read_all`` lists them."""

    def __init__(self, client: MavlinkClient) -> None:
        self.client = client
        self.values: dict[int, tuple[str, float]] = {}  # index -> (name, value)
        self.count: int | None = None
        self._last_wall = 0.0
        client.add_listener(self._on_message)

    def _on_message(self, msg: MavMessage, wall: float) -> None:
        if msg.get_type() != "PARAM_VALUE":
            return

        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        self.count = int(msg.param_count)
        if 0 <= msg.param_index < 0xFFFF:  # 65535: an answer to a PARAM_SET, not a listed index
            value = decode(float(msg.param_value), int(msg.param_type))
            # PARAM_VALUE carries a float32: 7 significant digits are what the vehicle holds
            self.values[int(msg.param_index)] = (name.rstrip("\x00"), float(f"{value:.7g}"))
        self._last_wall = wall

    def _missing(self) -> list[int]:
        return [] if self.count is None else [i for i in range(self.count) if i not in self.values]

    def read_all(self, timeout_s: float = LIST_TIMEOUT_S) -> dict[str, Any]:
        """Request the whole list, fill gaps one by one; return ``{"params", "complete", "count"}``."""
        c = self.client
        mav = c.conn.mav
        target = c.target_system or 1
        c.send(mav.param_request_list_encode(target, 1))
        start = time.monotonic()
        end = start + timeout_s
        asked = 0.0  # wall time the missing indices were last asked for
        while time.monotonic() < end:
            time.sleep(0.02)
            if self.count is not None and not self._missing():
                break
            now = time.monotonic()
            # the parameter protocol's gap filling, as QGroundControl does it: after each QUIET_S without an
            # answer, ask again for what is still missing (on a lossy link a request or its answer is lost:
            # at 20 % each way, 36 % of them; asked once, the list stayed incomplete and waited the whole
            # timeout, 10 s before every arming); a list request that got no answer at all is sent again
            if now - max(self._last_wall, asked, start) > QUIET_S:
                if self.count is None:  # no answer at all: the request itself was lost
                    c.send(mav.param_request_list_encode(target, 1))
                for i in self._missing():
                    c.send(mav.param_request_read_encode(target, 1, b"", i))
                asked = now
        params = {name: value for _, (name, value) in sorted(self.values.items())}
        return {"params": params, "complete": self.count is not None and not self._missing(),
                "count": self.count}
