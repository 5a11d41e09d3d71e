"""GAINS.toml: controller gains by the firmware's own parameter names (`hil tune -o`, `--gains`).

    # written by hil tune ...
    [pid]
    "posCtlPid.xKp" = 2.5
    "posCtlPid.yKp" = 2.5

    [mellinger]
    "ctrlMel.kp_xy" = 0.55

One table per controller (pid, mellinger, lee), keys the firmware's
``group.name`` parameters (``firmware_model.crazyflie.firmware_params``),
values finite numbers. A dotted key written bare (``posCtlPid.xKp = 2.5``,
which TOML reads as a nested table) means the same. Refused, exit 2 with the
file and key named: an unknown controller table, an unknown or unmodelled
parameter name, a non-number, a value outside the band the vehicle accepts
over PARAM_SET (`firmware_model.px4.params.gain_range`: the same bound for
simulate, campaign, emulate and fly), and the two firmware names of one
emulated gain (``posCtlPid.xKp``/``yKp``) given different values. The file
is read through `trajectories.files.read_input_text` (regular files, 1 MiB).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.firmware_params import FIRMWARE_PARAMS, firmware_names
from firmware_model.px4.params import gain_range
from trajectories.errors import InputError
from trajectories.files import read_input_text


@dataclass(frozen=True)
class GainsFile:
    """A parsed GAINS.toml: per controller, firmware parameter name -> value (as given)."""

    source: str
    tables: Mapping[str, Mapping[str, float]]

    def model_gains(self, controller: str) -> dict[str, float]:
        """Return ``controller``'s overrides by emulated gain name (``Simulator.set_gain`` names); {} if none."""
        table = FIRMWARE_PARAMS.get(controller, {})
        return {table[fw]: v for fw, v in self.tables.get(controller, {}).items()}

    def for_controller(self, controller: str) -> tuple[tuple[str, float], ...]:
        """Return ``model_gains(controller)`` as a sorted, picklable, hashable tuple."""
        return tuple(sorted(self.model_gains(controller).items()))


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _number(where: str, value: Any) -> float:
    """Return ``value`` as a finite float; InputError naming ``where`` (a 400-digit integer too, not OverflowError)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: must be a finite number, got {_short(value)}")
    if isinstance(value, int) and abs(value) > 2 ** 53:  # float() of a huge int overflows; no gain is that large
        digits = len(str(abs(value)))
        raise InputError(f"{where}: must be a finite number of a gain's size, got an integer of {digits} digits")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{where}: must be a finite number, got {value!r}")
    return v


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:57]}..."


def _band(controller: str, gain: str) -> tuple[float, float]:
    """Return the [min, max] the vehicle accepts for emulated gain ``gain`` of ``controller`` over PARAM_SET."""
    spec = next(g for g in CONTROLLERS[controller].gains if g.name == gain)
    return gain_range(spec.name, spec.default)


def parse_gains(data: Mapping[str, Any], source: str) -> GainsFile:
    """Return the GainsFile of a parsed TOML document; InputError naming ``source`` and the key."""
    tables: dict[str, dict[str, float]] = {}
    for controller, table in data.items():
        if controller not in FIRMWARE_PARAMS:
            raise InputError(f"{source}: [{controller}]: unknown controller (have: {', '.join(FIRMWARE_PARAMS)})")
        if not isinstance(table, Mapping):
            raise InputError(f"{source}: {controller}: expected a table [{controller}]")
        known = FIRMWARE_PARAMS[controller]
        by_gain: dict[str, tuple[str, float]] = {}
        values: dict[str, float] = {}
        for name, value in _flatten(table).items():
            where = f"{source}: [{controller}] {name}"
            if name not in known:
                raise InputError(f"{where}: unknown parameter of the firmware's {controller} controller "
                                 f"(have: {', '.join(sorted(known))})")
            gain, v = known[name], _number(where, value)
            lo, hi = _band(controller, gain)
            if not lo <= v <= hi:
                raise InputError(f"{where}: {v:g} is outside {lo:g}..{hi:g}, the band the vehicle accepts for "
                                 f"{gain} (0.5-2x its default, docs/CONTRACT.md)")
            if gain in by_gain and by_gain[gain][1] != v:
                raise InputError(f"{where}: {v!r} differs from {by_gain[gain][0]} = {by_gain[gain][1]!r}; the "
                                 f"emulated controller has one gain for both ({gain})")
            by_gain[gain] = (name, v)
            values[name] = v
        tables[controller] = values
    return GainsFile(source, tables)


def load_gains(path: str | Path | None) -> GainsFile | None:
    """Return the GainsFile at ``path`` (None: no file given); InputError (exit 2) naming the file on any fault."""
    if path is None:
        return None
    p = Path(path)
    text = read_input_text(p, "gains file (GAINS.toml)")
    try:
        data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:  # RecursionError: thousands of nested arrays
        raise InputError(f"{p}: {exc if isinstance(exc, tomllib.TOMLDecodeError) else 'nested too deeply'}") from None
    return parse_gains(data, str(p))


def render_gains(tables: Mapping[str, Mapping[str, float]], header: str = "") -> str:
    """Return GAINS.toml text for ``tables`` (controller -> emulated gain name -> value), in firmware names.

    Every firmware name of a gain is written (``posCtlPid.xKp`` and ``yKp``), so
    the file sets both axes on a real vehicle.
    """
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for controller, gains in tables.items():
        spec = CONTROLLERS[controller]
        if lines:
            lines.append("")
        lines.append(f"[{controller}]")
        for g in spec.gains:  # the controller's own order
            if g.name in gains:
                v = float(gains[g.name])
                if not math.isfinite(v):
                    raise ValueError(f"gain {g.name}: not finite: {v!r}")
                for fw in firmware_names(controller, g.name):
                    lines.append(f'"{fw}" = {v!r}')
    return "\n".join(lines) + "\n"


def gains_of(path: str | None, controller: str) -> dict[str, float]:
    """Return the GAINS.toml gains of ``controller`` by vehicle parameter name ({} without a file)."""
    gains = load_gains(path)
    return gains.model_gains(controller) if gains else {}
