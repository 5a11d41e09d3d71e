"""SESSION.toml: several vehicles in one `hil fly --session` (and `hil check --session`).

    [separation]
    min_m = 0.2                    # m, centre to centre: no two vehicles closer (references, predictions, flight)

    [vehicles.left]                # one table per vehicle; the name names its run directory OUT/left/
    vehicle = "emulated"           # emulated | MAVLINK_URL | crazyflie:CFLIB_URI | crazyflie:emulated
    trajectory = "S2-T4"           # a bundled trial id or a trajectory CSV (relative: to this file)
    offset = [0.0, 0.15, 0.0]      # m, lab: added to the profile's placement origin (default 0, 0, 0)
    profile = "lab.toml"           # optional lab profile (relative: to this file); default built-in
    controller = "pid"             # optional, pid | mellinger | lee
    mocap_body = "cf1"             # optional: the lab's rigid-body name of this vehicle (default cf<1+N>)
    instance = 3                   # optional: its emulator/gateway instance (default: the next from --instance)

    [vehicles.right]
    vehicle = "emulated"
    trajectory = "S2-T4"
    offset = [0.0, -0.15, 0.0]

Names: 1-32 of ``A-Z a-z 0-9 _ -``; 1..MAX_VEHICLES vehicles. Unknown tables or keys, wrong types,
out-of-range values: `InputError` ``FILE: [table] key: reason`` (exit 2), as a lab profile's. The file
is read through `trajectories.files.read_input_text` (a regular file, 1 MiB at most).
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from firmware_model.options import Controller
from firmware_model.wire.ports import MAX_INSTANCE
from firmware_model.wire.vehicle_url import parse_vehicle
from trajectories.errors import InputError
from trajectories.files import read_input_text

MAX_VEHICLES = 10  # instances 0..39 leave room; a lab flies two to four
MIN_SEPARATION_M = (0.01, 10.0)  # m, bounds of [separation] min_m
MAX_OFFSET_M = 1000.0  # m, |offset| per axis (the lab extent of a profile's origin)
NAME = re.compile(r"[A-Za-z0-9_-]{1,32}")
BODY = re.compile(r"[A-Za-z0-9_-]{1,16}")  # mocap body names: the frame payload's 16 bytes
VEHICLE_KEYS = {"vehicle", "trajectory", "offset", "profile", "controller", "mocap_body", "instance"}


@dataclass(frozen=True)
class VehicleEntry:
    """One vehicle of a session file, validated (files not read yet: the run loads them)."""

    name: str
    vehicle: str  # as --vehicle takes it
    trajectory: str  # bundled id or a path (resolved against the session file's directory)
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, lab, added to the placement origin
    profile: str | None = None  # a path, resolved as ``trajectory``
    controller: Controller = Controller.PID
    mocap_body: str | None = None  # None: cf<1+instance>
    instance: int | None = None  # the emulated instance (ports 14540+N); None: allocated from --instance on


@dataclass(frozen=True)
class SessionFile:
    """A parsed SESSION.toml."""

    source: str
    min_separation_m: float
    vehicles: tuple[VehicleEntry, ...]


def load_session(path: str) -> SessionFile:
    """Return the parsed session file at ``path``; InputError naming the file and key."""
    text = read_input_text(path, "session file")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"at line (\d+)", str(exc))
        raise InputError(f"{path}: {'line ' + m.group(1) + ': ' if m else ''}invalid TOML: {exc}") from None
    return session_from_mapping(doc, str(path), Path(path).parent)


def session_from_mapping(doc: Mapping[str, Any], source: str, base: Path = Path(".")) -> SessionFile:
    """Return the SessionFile of a parsed TOML document; relative files are resolved against ``base``."""
    for table in doc:
        if table not in ("separation", "vehicles"):
            raise InputError(f"{source}: [{table}]: unknown table (expected [separation] and [vehicles.NAME])")
    sep = _table(doc, "separation", source, "[separation]")
    if set(sep) - {"min_m"}:
        raise InputError(f"{source}: [separation] {sorted(set(sep) - {'min_m'})[0]}: unknown key (expected min_m)")
    if "min_m" not in sep:
        raise InputError(f"{source}: [separation] min_m: missing (the least distance between two vehicles, m)")
    min_m = _number(sep["min_m"], source, "[separation] min_m")
    lo, hi = MIN_SEPARATION_M
    if not lo <= min_m <= hi:
        raise InputError(f"{source}: [separation] min_m: must be within {lo:g}..{hi:g} m, not {min_m:g}")
    vehicles = _table(doc, "vehicles", source, "[vehicles]")
    if not 1 <= len(vehicles) <= MAX_VEHICLES:
        raise InputError(f"{source}: [vehicles]: give 1..{MAX_VEHICLES} vehicles as [vehicles.NAME] tables, "
                         f"not {len(vehicles)}")
    entries = tuple(_vehicle(name, body, source, base) for name, body in vehicles.items())
    return SessionFile(source, min_m, entries)


def _table(doc: Mapping[str, Any], key: str, source: str, where: str) -> Mapping[str, Any]:
    body = doc.get(key)
    if not isinstance(body, Mapping):
        raise InputError(f"{source}: {where}: missing or not a table")
    return body


def _number(v: Any, source: str, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InputError(f"{source}: {where}: must be a finite number, not {v!r}")
    return float(v)


def _vehicle(name: str, body: Any, source: str, base: Path) -> VehicleEntry:
    where = f"[vehicles.{name}]"
    if not NAME.fullmatch(name):
        raise InputError(f"{source}: {where}: a name is 1-32 of A-Z a-z 0-9 _ - (it names a run directory)")
    if not isinstance(body, Mapping):
        raise InputError(f"{source}: {where}: must be a table")
    unknown = sorted(set(body) - VEHICLE_KEYS)
    if unknown:
        raise InputError(f"{source}: {where} {unknown[0]}: unknown key (expected {', '.join(sorted(VEHICLE_KEYS))})")
    for key in ("vehicle", "trajectory"):
        if key not in body:
            raise InputError(f"{source}: {where} {key}: missing")
    strings = {k: body[k] for k in ("vehicle", "trajectory", "profile", "controller", "mocap_body") if k in body}
    for k, v in strings.items():
        if not isinstance(v, str) or not v:
            raise InputError(f"{source}: {where} {k}: must be a non-empty string, not {v!r}")
    parse_vehicle(strings["vehicle"], f"{source}: {where} vehicle")
    controller = strings.get("controller", Controller.PID.value)
    if controller not in {c.value for c in Controller}:
        raise InputError(f"{source}: {where} controller: {controller!r}: expected one of "
                         f"{', '.join(c.value for c in Controller)}")
    body_name = strings.get("mocap_body")
    if body_name is not None and not BODY.fullmatch(body_name):
        raise InputError(f"{source}: {where} mocap_body: 1-16 of A-Z a-z 0-9 _ -, not {body_name!r}")
    offset = body.get("offset", [0.0, 0.0, 0.0])
    if not isinstance(offset, list) or len(offset) != 3:
        raise InputError(f"{source}: {where} offset: must be [x, y, z] in metres, not {offset!r}")
    off = tuple(_number(v, source, f"{where} offset") for v in offset)
    if any(abs(v) > MAX_OFFSET_M for v in off):
        raise InputError(f"{source}: {where} offset: each within +-{MAX_OFFSET_M:g} m")
    profile = strings.get("profile")
    instance = body.get("instance")
    if instance is not None and (isinstance(instance, bool) or not isinstance(instance, int)
                                 or not 0 <= instance <= MAX_INSTANCE):
        raise InputError(f"{source}: {where} instance: must be an integer within 0..{MAX_INSTANCE}, not {instance!r}")
    return VehicleEntry(name=name, vehicle=strings["vehicle"], trajectory=_resolve(strings["trajectory"], base),
                        offset=(off[0], off[1], off[2]), profile=None if profile is None else _resolve(profile, base),
                        controller=Controller(controller), mocap_body=body_name, instance=instance)


def _resolve(spec: str, base: Path) -> str:
    """Return ``spec`` relative to ``base`` when that names a file, else as given (a bundled id)."""
    here = base / spec
    return str(here) if not Path(spec).is_absolute() and here.is_file() else spec
