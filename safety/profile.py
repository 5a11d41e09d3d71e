"""The lab profile (TOML): where trajectories are placed, the fence, the limits, the failsafes.

One file describes one lab set-up (``docs/CONTRACT.md``, "Lab profile")::

    [placement]  origin = [x, y, z] (m), scale
    [fence]      min = [x, y, z], max = [x, y, z] (m), margin (m)
    [geo]        origin = [lat deg, lon deg, alt m AMSL] of the lab floor (default: PX4 SITL's home)
    [limits]     max_speed (m/s), max_accel (m/s^2), max_deviation (m)
    [failsafe]   action = "land" | "hold", mocap_timeout_s, link_timeout_s
    [vehicle]    model = "cf2.0" | "cf2.1" | "cf2.1+" and raw overrides of the emulated vehicle's parameters;
                 decks = ["flow2", "zranger2"]: the expansion decks the emulated Crazyflie carries
    [estimate]   the delays a vehicle flies with: mocap rate_hz, latency_s, pos_noise_m, vel_noise_mps,
                 dropout, link_latency_s; model = "direct" | "kalman" (the firmware's Kalman filter, with
                 mocap = "position" | "pose", ext_*_std, imu_* noise and bias)
                 (firmware_model.crazyflie.estimate.EstimateModel)

Missing keys take the defaults below (the ones of CONTRACT.md); unknown
tables or keys, wrong types, non-finite numbers, numbers outside the
physical `BOUNDS` (and coordinates beyond ``LAB_EXTENT_M``) and impossible combinations
are refused with an `InputError` naming ``FILE: [table] key: reason`` (exit 2),
because a typo in a safety file must never turn into a silently ignored limit.
The ``[vehicle]`` and ``[estimate]`` tables are kept as raw str -> number mappings (``model`` a
string, ``decks`` a list of strings, ``[estimate] mocap`` a string and its ``imu_*_bias`` lists of 3):
only `firmware_model.crazyflie` (params.py, estimate.py, decks.py) knows which keys exist there, and validates them.
"""

from __future__ import annotations

import enum
import math
import re
import tomllib
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

from trajectories.errors import InputError, values
from trajectories.files import read_input_file

Vec3 = tuple[float, float, float]  # m, lab frame z-up; safety's own (it may not import firmware_model.wire.frames)

class FailsafeAction(enum.StrEnum):
    """What the runtime monitor commands on a fence breach or a stale mocap/estimate ([failsafe] action)."""

    LAND = "land"
    HOLD = "hold"  # hover, then land after the hold bound (or at Ctrl-C)


ACTIONS = values(FailsafeAction)

# Physical bounds on every profile number (table -> key -> (low, high), inclusive, SI units).
# A lab is at most a few hundred metres across and a multirotor that flies a kick replay has
# speeds of m/s; beyond these a value is a typo (max_speed 1e308) that would overflow the
# guard's arithmetic, so it is refused with its bound rather than flown.
LAB_EXTENT_M = 1000.0  # m, |coordinate| of the origin and of every fence corner
BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "placement": {"scale": (1e-3, 100.0)},
    "fence": {"margin": (0.0, 10.0)},
    "limits": {"max_speed": (1e-3, 50.0), "max_accel": (1e-2, 200.0), "max_deviation": (0.0, 10.0)},
    "failsafe": {"mocap_timeout_s": (1e-3, 60.0), "link_timeout_s": (1e-2, 600.0)},
}


@dataclass(frozen=True)
class Placement:
    """Where and how large a trajectory flies in the lab frame (z up)."""

    origin: Vec3 = (0.0, 0.0, 1.0)  # m, lab point where the trajectory's first sample lands
    scale: float = 1.0  # metres of flight per metre of ankle motion, > 0


@dataclass(frozen=True)
class Fence:
    """The lab's fence box; setpoints are kept ``margin`` inside it."""

    min: Vec3 = (-1.0, -1.0, 0.2)  # m, lower corner
    max: Vec3 = (1.0, 1.0, 2.0)  # m, upper corner
    margin: float = 0.1  # m, setpoints stay this far inside every face

    @property
    def inner_min(self) -> Vec3:
        """Lower corner of the fence minus the margin (m)."""
        return tuple(v + self.margin for v in self.min)  # type: ignore[return-value]

    @property
    def inner_max(self) -> Vec3:
        """Upper corner of the fence minus the margin (m)."""
        return tuple(v - self.margin for v in self.max)  # type: ignore[return-value]


@dataclass(frozen=True)
class Limits:
    """Limits of the setpoint stream the guard enforces and `hil check` verifies."""

    max_speed: float = 1.0  # m/s, > 0, norm of the setpoint velocity
    max_accel: float = 8.0  # m/s^2, > 0, norm of the setpoint acceleration
    max_deviation: float = 0.02  # m, >= 0: shaping may move a setpoint this far, else `hil check` refuses


@dataclass(frozen=True)
class Failsafe:
    """What the runtime monitor does when the flight goes wrong."""

    action: FailsafeAction = FailsafeAction.LAND  # on a fence breach or a stale mocap/estimate
    mocap_timeout_s: float = 0.2  # s, > 0: mocap/estimate older than this -> action
    link_timeout_s: float = 1.0  # s, > 0: vehicle telemetry older than this -> abort


@dataclass(frozen=True)
class Geo:
    """Where the lab is on Earth: the emulated vehicle's global position and home derive from it."""

    origin: tuple[float, float, float] | None = None  # (lat deg, lon deg, alt m AMSL) of the lab floor's origin;
    # None: PX4 SITL's default home (firmware_model.px4.geo.PX4_SITL_HOME), as a simulated GPS would report


@dataclass(frozen=True)
class LabProfile:
    """A validated lab profile; build it with `load_profile`."""

    placement: Placement = Placement()
    fence: Fence = Fence()
    limits: Limits = Limits()
    failsafe: Failsafe = Failsafe()
    # raw [vehicle], validated by firmware_model
    vehicle: Mapping[str, float | str | list[str]] = field(default_factory=dict, hash=False)
    source: str = "defaults"  # the profile's path, or "defaults"
    # raw [estimate], validated by firmware_model
    estimate: Mapping[str, Any] = field(default_factory=dict, hash=False)
    geo: Geo = Geo()

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicle", MappingProxyType(dict(self.vehicle)))
        object.__setattr__(self, "estimate", MappingProxyType(dict(self.estimate)))


DEFAULT_PROFILE = LabProfile()

# table -> key -> kind; kinds: "vec3", "number", "action"
_SCHEMA: dict[str, dict[str, str]] = {
    "placement": {"origin": "vec3", "scale": "number"},
    "fence": {"min": "vec3", "max": "vec3", "margin": "number"},
    "limits": {"max_speed": "number", "max_accel": "number", "max_deviation": "number"},
    "failsafe": {"action": "action", "mocap_timeout_s": "number", "link_timeout_s": "number"},
    "geo": {"origin": "vec3"},
}
_RAW = ("vehicle", "estimate")  # tables whose keys firmware_model validates
_AXES = "xyz"


def load_profile(path: str | None) -> LabProfile:
    """Return the validated `LabProfile` read from the TOML file ``path`` (None: the defaults).

    Raises
    ------
    InputError
        ``FILE: [table] key: reason`` for unreadable files, TOML syntax errors
        (with the line), unknown tables or keys, wrong types, non-finite or
        impossible values.
    """
    if path is None:
        return DEFAULT_PROFILE
    raw = read_input_file(path, "lab profile")
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: {_toml_where(str(exc))}invalid TOML: {exc}") from None
    return profile_from_mapping(doc, source=str(path))


def profile_from_mapping(doc: Mapping[str, Any], source: str = "<profile>") -> LabProfile:
    """Return the validated `LabProfile` of an already-parsed TOML document (tables -> keys -> values)."""
    for table, body in doc.items():
        if table not in _RAW and table not in _SCHEMA:
            known = ", ".join(f"[{t}]" for t in (*_SCHEMA, *_RAW))
            if isinstance(body, Mapping):
                raise InputError(f"{source}: [{table}]: unknown table (known: {known})")
            raise InputError(f"{source}: {table}: unknown key outside any table (tables: {known})")
        if not isinstance(body, Mapping):
            raise InputError(f"{source}: {table}: must be a table [{table}], not a value")
    values: dict[str, dict[str, Any]] = {}
    for table, keys in _SCHEMA.items():
        body = doc.get(table, {})
        for key in body:
            if key not in keys:
                raise InputError(f"{source}: [{table}] {key}: unknown key (known: {', '.join(keys)})")
        values[table] = {key: _convert(source, table, key, kind, body[key])
                         for key, kind in keys.items() if key in body}
    vehicle = _vehicle(source, doc.get("vehicle", {}))
    estimate = _estimate(source, doc.get("estimate", {}))

    placement = Placement(**values["placement"])
    fence = Fence(**values["fence"])
    limits = Limits(**values["limits"])
    failsafe = Failsafe(**values["failsafe"])
    _check_values(source, placement, fence, limits, failsafe)
    geo = Geo(**values["geo"])
    if geo.origin is not None and not (-90.0 <= geo.origin[0] <= 90.0 and -180.0 <= geo.origin[1] <= 180.0):
        raise InputError(f"{source}: [geo] origin: [latitude, longitude, altitude] must have latitude within "
                         f"-90..90 and longitude within -180..180 degrees, not {list(geo.origin)}")
    return LabProfile(placement, fence, limits, failsafe, vehicle, source, estimate, geo)


def _toml_where(message: str) -> str:
    """Return ``line N: `` from a tomllib message ``... (at line N, column M)``, or ''."""
    m = re.search(r"at line (\d+)", message)
    return f"line {m.group(1)}: " if m else ""


def _number(source: str, table: str, key: str, value: Any) -> float:
    # bool is an int subclass in Python: `scale = true` must not become 1.0
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{source}: [{table}] {key}: must be a number, not {_tname(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise InputError(f"{source}: [{table}] {key}: must be finite, not {value}")
    return out


def _convert(source: str, table: str, key: str, kind: str, value: Any) -> Any:
    if kind == "number":
        return _number(source, table, key, value)
    if kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            raise InputError(f"{source}: [{table}] {key}: must be a list of 3 numbers [x, y, z], not {_tname(value)}")
        return tuple(_number(source, table, f"{key}[{i}]", v) for i, v in enumerate(value))
    if not isinstance(value, str) or value not in ACTIONS:
        raise InputError(f"{source}: [{table}] {key}: must be one of {', '.join(repr(a) for a in ACTIONS)}, not "
                         f"{value!r}")
    return FailsafeAction(value)


def _vehicle(source: str, body: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in body.items():
        if key == "decks":  # deck names; firmware_model.crazyflie.decks validates them
            if not isinstance(value, list) or not all(isinstance(d, str) for d in value):
                raise InputError(f"{source}: [vehicle] decks: must be a list of deck names such as [\"flow2\"], "
                                 f"not {_tname(value)}")
            out[key] = value
            continue
        if key == "model":  # the variant's name; firmware_model.crazyflie.params.VARIANTS validates it
            if not isinstance(value, str):
                raise InputError(f"{source}: [vehicle] model: must be a string such as \"cf2.1+\", not {_tname(value)}")
            out[key] = value
            continue
        if key == "firmware":  # a release tag; firmware_model.crazyflie.release validates which
            if not isinstance(value, str):
                raise InputError(f"{source}: [vehicle] firmware: must be a release tag in quotes such as "
                                 f"\"2026.08\", not {_tname(value)}")
            out[key] = value
            continue
        if isinstance(value, Mapping):
            raise InputError(f"{source}: [vehicle] {key}: must be a number, not a table")
        out[key] = _number(source, "vehicle", key, value)
    return out


def _estimate(source: str, body: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in body.items():
        if key in ("model", "mocap"):  # names; firmware_model.crazyflie.estimate.MODELS / MOCAP_KINDS validate them
            if not isinstance(value, str):
                raise InputError(f"{source}: [estimate] {key}: must be a string in quotes such as \"kalman\", "
                                 f"not {_tname(value)}")
            out[key] = value
        elif key in ("imu_acc_bias_mps2", "imu_gyro_bias_radps"):
            if not isinstance(value, list) or len(value) != 3:
                raise InputError(f"{source}: [estimate] {key}: must be a list of 3 numbers [x, y, z], "
                                 f"not {_tname(value)}")
            out[key] = [_number(source, "estimate", f"{key}[{i}]", v) for i, v in enumerate(value)]
        else:
            out.update(_raw_numbers(source, "estimate", {key: value}))
    return out


def _raw_numbers(source: str, table: str, body: Mapping[str, Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in body.items():
        if isinstance(value, Mapping):
            raise InputError(f"{source}: [{table}] {key}: must be a number, not a table")
        out[key] = _number(source, table, key, value)
    return out


def _check_values(source: str, placement: Placement, fence: Fence, limits: Limits, failsafe: Failsafe) -> None:
    def bad(table: str, key: str, reason: str) -> InputError:
        return InputError(f"{source}: [{table}] {key}: {reason}")

    parts = {"placement": placement, "fence": fence, "limits": limits, "failsafe": failsafe}
    for table, keys in BOUNDS.items():
        for key, (low, high) in keys.items():
            v = getattr(parts[table], key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and low <= v <= high):
                why = f"must be within {low:g}..{high:g}, not {v:g}" if isinstance(v, (int, float)) else None
                raise bad(table, key, why or "must be a number")
    for table, key, vec in (("placement", "origin", placement.origin), ("fence", "min", fence.min),
                            ("fence", "max", fence.max)):
        for axis, v in zip(_AXES, vec, strict=True):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and abs(v) <= LAB_EXTENT_M):
                raise bad(table, key, f"{axis} = {v:g} is beyond the +-{LAB_EXTENT_M:g} m a lab may span")
    for i, axis in enumerate(_AXES):
        lo, hi = fence.min[i], fence.max[i]
        if lo >= hi:
            raise bad("fence", "min", f"{axis} = {lo:g} must be below max {axis} = {hi:g}")
        if hi - lo <= 2.0 * fence.margin:
            raise bad(
                "fence", "margin",
                f"{fence.margin:g} m leaves no room along {axis}: the fence is {hi - lo:g} m wide, needs more than "
                "2*margin",
            )
    lo_in, hi_in = fence.inner_min, fence.inner_max
    for i, axis in enumerate(_AXES):
        o = placement.origin[i]
        if not lo_in[i] <= o <= hi_in[i]:
            raise bad(
                "placement", "origin",
                f"{axis} = {o:g} is outside the fence minus the margin ({lo_in[i]:g}..{hi_in[i]:g} m)",
            )
    if failsafe.action not in ACTIONS:
        raise bad("failsafe", "action",
                  f"must be one of {', '.join(repr(a) for a in ACTIONS)}, not {failsafe.action!r}")


def validate_profile(profile: LabProfile) -> LabProfile:
    """Return ``profile`` if every number is within `BOUNDS` and consistent, else raise InputError.

    `load_profile` does this for files; the guard does it for profiles built in code.
    """
    _check_values(profile.source, profile.placement, profile.fence, profile.limits, profile.failsafe)
    return profile


def _tname(value: Any) -> str:
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, Mapping):
        return "a table"
    return type(value).__name__
