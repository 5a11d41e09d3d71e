"""A session protocol (``--protocol FILE``): phases with durations and rules, as in the mobile paradigm.

    [[phase]]
    name = "baseline"        # free text; kick rates are reported per phase
    duration_s = 180
    rule = "none"            # mirror | reward | none
    calibrate = true         # calibrate the kick amplitude on this phase (default: true for "baseline")

Rovee-Collier's mobile paradigm runs a non-reinforced baseline (the infant's
spontaneous kick rate), an acquisition phase in which kicks move the mobile,
and an extinction phase without reinforcement (Rovee & Rovee 1969; 3/6/3
minutes in the issue's target session). Unknown keys are refused naming the
file and the phase.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass

from hil.live.rules import RuleName
from trajectories.errors import InputError, parse_choice
from trajectories.files import read_input_file

PHASE_KEYS = ("name", "duration_s", "rule", "calibrate")


@dataclass(frozen=True)
class Phase:
    """One phase of a session."""

    name: str
    duration_s: float | None  # s, None: until the source ends (a session without --protocol)
    rule: RuleName
    calibrate: bool = False  # at its end the kick amplitude is calibrated on its movements


def load_protocol(path: str) -> tuple[Phase, ...]:
    """Return the phases of a protocol file; InputError naming the file, phase and key when malformed."""
    try:
        doc = tomllib.loads(read_input_file(path, "protocol").decode("utf-8", errors="replace"))
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    extra = set(doc) - {"phase"}
    if extra:
        raise InputError(f"{path}: {sorted(extra)[0]}: unknown key (a protocol is a list of [[phase]] tables)")
    raw = doc.get("phase")
    if not isinstance(raw, list) or not raw:
        raise InputError(f"{path}: no [[phase]] table")
    phases = []
    for i, ph in enumerate(raw, 1):
        where = f"{path}: phase {i}"
        unknown = set(ph) - set(PHASE_KEYS)
        if unknown:
            raise InputError(f"{where}: {sorted(unknown)[0]}: unknown key (known: {', '.join(PHASE_KEYS)})")
        name = ph.get("name")
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"{where}: name: a non-empty string is required")
        dur = ph.get("duration_s")
        if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not (math.isfinite(dur) and 0 < dur <= 86400):
            raise InputError(f"{where}: duration_s: a number of seconds within (0, 86400] is required")
        rule = parse_choice(RuleName, ph.get("rule", ""), f"{where}: rule", "rule")
        calibrate = ph.get("calibrate", name == "baseline")
        if not isinstance(calibrate, bool):
            raise InputError(f"{where}: calibrate: true or false")
        phases.append(Phase(name, float(dur), rule, calibrate))
    return tuple(phases)
