"""A controller gain as a named, sourced number: the unit of ``Simulator.gains()`` / ``set_gain``."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Gain:
    """One tunable number of a controller (PX4-param-style name, <= 16 characters)."""

    name: str  # e.g. "CF_PID_XY_KP"; also the MAVLink parameter id
    default: float  # in ``unit``
    unit: str  # e.g. "1/s", "deg", "PWM"
    source: str  # where the default comes from (firmware file and symbol)

    def __post_init__(self) -> None:
        if len(self.name) > 16:
            raise ValueError(f"gain name {self.name!r} is longer than a MAVLink param id (16)")
