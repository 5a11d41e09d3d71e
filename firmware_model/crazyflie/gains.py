"""A controller gain as a named, sourced number (the unit of ``Simulator.gains()`` / ``set_gain``), and the
firmware parameters that hold it.

A real Crazyflie exposes its controller gains as ``group.name`` parameters
(PARAM_GROUP_START / PARAM_ADD in the controller sources). Each controller
module declares, beside its ``GAINS``, the ``FirmwareParam`` rows of those
parameters in the order the firmware's TOC lists them; every firmware-name
table (``firmware_params.FIRMWARE_PARAMS``, the CRTP parameter TOC of
``firmware_model.crtp.names``) derives from these rows.
"""

from __future__ import annotations

import enum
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


class ParamType(enum.StrEnum):
    """The C type a firmware parameter is declared with (param.h PARAM_FLOAT, PARAM_UINT16)."""

    FLOAT = "float"
    UINT16 = "uint16"


@dataclass(frozen=True)
class FirmwareParam:
    """One firmware parameter (``PARAM_ADD`` / ``PARAM_ADD_CORE``) that holds an emulated gain.

    Where the firmware has one parameter per axis and the model one gain (x and y,
    roll and pitch, whose firmware defaults are equal), two rows name that gain:
    writing either sets both.
    """

    name: str  # "group.name", e.g. "posCtlPid.xKp"
    gain: str  # the Gain.name of the same controller it holds
    ctype: ParamType = ParamType.FLOAT
    persistent: bool = True  # PARAM_PERSISTENT: stored in the firmware's EEPROM
    core: bool = False  # PARAM_CORE: part of the firmware's stable API

    @property
    def group(self) -> str:
        return self.name.partition(".")[0]

    @property
    def short_name(self) -> str:
        return self.name.partition(".")[2]
