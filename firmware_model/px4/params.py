"""The vehicle's parameters as PX4 serves them over MAVLink's PARAM protocol (bytewise int encoding).

PX4 sends every parameter value in PARAM_VALUE's float field; an INT32
parameter's four bytes are copied into that float unchanged
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), not converted, so 4 travels
as the float whose bit pattern is 0x00000004. ``encode``/``decode`` own that
rule; PARAM_SET values are decoded with the type the sender declares.

Parameters are listed sorted by name, as PX4 does, so an index is stable for
the life of the process.

Every parameter carries PX4's metadata (``*_params.c``/``module.yaml``):
type, min, max, unit and a description. A write is refused, as PX4 refuses
it, when its declared type is not the parameter's, when the value is not
finite or outside [min, max], or when the parameter's own check says no; the
vehicle then answers with the value still in force and a STATUSTEXT naming
the reason. Controller gains are bounded by `gain_range`: a band around the
firmware default inside which the emulated vehicle still hovers and settles
(tests/test_vehicle_params.py flies every bound).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Callable

MAV_PARAM_TYPE_INT32 = 6  # MAV_PARAM_TYPE (common.xml)
MAV_PARAM_TYPE_REAL32 = 9


def encode(value: float, param_type: int) -> float:
    """Return the PARAM_VALUE float that carries ``value`` of ``param_type`` (PX4 bytewise for ints)."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode(wire: float, param_type: int) -> float:
    """Return the value a PARAM_SET/PARAM_VALUE float carries for ``param_type``."""
    if param_type == MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


TYPE_NAMES = {MAV_PARAM_TYPE_INT32: "INT32", MAV_PARAM_TYPE_REAL32: "FLOAT"}

# Gains: within [GAIN_BAND[0], GAIN_BAND[1]] x the firmware default; a gain whose default is 0
# (an unused integral or derivative term) may go up to GAIN_ZERO_MAX. Model quantities that the
# thrust depends on directly (mass, base thrust, thrust map) get a narrower band: half the mass
# in CF_LEE_MASS already leaves the vehicle 0.3 m low; tests/test_vehicle_params.py hovers at every bound.
GAIN_BAND = (0.5, 2.0)
GAIN_ZERO_MAX = 1.0
_NARROW_BANDS = {
    "CF_PID_THR_BASE": (0.8, 1.25), "CF_PID_THR_MIN": (0.5, 1.5), "CF_MEL_MASS": (0.8, 1.25),
    "CF_MEL_MTHRUST": (0.8, 1.25), "CF_LEE_MASS": (0.9, 1.1), "CF_LEE_KW_XY": (0.75, 2.0),
}


def gain_range(name: str, default: float) -> tuple[float, float]:
    """Return the [min, max] a controller gain ``name`` with firmware ``default`` may be set to."""
    if default == 0.0:
        return 0.0, GAIN_ZERO_MAX
    lo, hi = _NARROW_BANDS.get(name, GAIN_BAND)
    a, b = default * lo, default * hi
    return (min(a, b), max(a, b))


@dataclass
class Param:
    """One parameter: name (<= 16 chars), type, value, PX4-style metadata, and how a new value is checked and
    applied."""

    name: str
    param_type: int  # MAV_PARAM_TYPE_INT32 or MAV_PARAM_TYPE_REAL32
    value: float
    check: Callable[[float], str | None] | None = None  # returns why a value is refused (now), or None
    apply: Callable[[float], None] | None = None  # called after an accepted change
    min: float = -math.inf  # in ``unit``, inclusive
    max: float = math.inf  # in ``unit``, inclusive
    unit: str = ""
    description: str = ""


def one_of(*allowed: int) -> Callable[[float], str | None]:
    """Return a check refusing integers not in ``allowed``."""

    def check(v: float) -> str | None:
        return None if int(v) in allowed else f"must be one of {', '.join(str(a) for a in allowed)}"

    return check


class ParamTable:
    """The parameter set: lookup by name or index, and validated changes."""

    def __init__(self, params: list[Param]) -> None:
        self._by_name: dict[str, Param] = {}
        for p in params:
            if len(p.name) > 16:
                raise ValueError(f"parameter name longer than 16 characters: {p.name}")
            self._by_name[p.name] = p
        self._order = sorted(self._by_name)

    def __len__(self) -> int:
        return len(self._order)

    def __contains__(self, name: str) -> bool:
        return name in self._by_name

    def get(self, name: str) -> float:
        """Return the current value of parameter ``name``."""
        return self._by_name[name].value

    def by_index(self, index: int) -> Param | None:
        """Return the parameter at ``index`` in the listing order, or None."""
        if 0 <= index < len(self._order):
            return self._by_name[self._order[index]]
        return None

    def by_name(self, name: str) -> Param | None:
        """Return the parameter called ``name``, or None."""
        return self._by_name.get(name)

    def index_of(self, name: str) -> int:
        """Return the listing index of ``name``."""
        return self._order.index(name)

    def set(self, name: str, value: float, param_type: int | None = None) -> str | None:
        """Set ``name`` to ``value``; return why it was refused (the value then stays), or None.

        ``param_type``: the MAV_PARAM_TYPE the writer declared (PARAM_SET); a different one is refused.
        """
        p = self._by_name[name]
        if param_type is not None and param_type != p.param_type:
            got = TYPE_NAMES.get(param_type, f"type {param_type}")
            return f"type {got}, must be {TYPE_NAMES[p.param_type]}"
        if not math.isfinite(value):
            return "must be finite"
        if p.param_type == MAV_PARAM_TYPE_INT32:
            if value != int(value):
                return f"must be an integer, not {value:g}"
            value = float(int(value))
        if not p.min <= value <= p.max:
            return f"must be in [{p.min:g}, {p.max:g}]{' ' + p.unit if p.unit else ''}"  # short: one STATUSTEXT
        if p.check is not None:
            why = p.check(value)
            if why is not None:
                return why
        if p.apply is not None:
            p.apply(value)
        p.value = value
        return None
