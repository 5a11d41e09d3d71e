"""The firmware's own parameter names (crazyflie-firmware's param groups) for the emulated controllers' gains.

A GAINS.toml written by `hil tune` in these names applies unchanged to the
emulator and to a real vehicle. The names are declared once, beside each
controller's gains (``FIRMWARE`` of ``controllers/pid.py``, ``mellinger.py``,
``lee.py``); this module and the CRTP parameter TOC (``firmware_model.crtp.names``)
derive from them. Where the model has one gain for two firmware axes, both
names map to it, and a file giving them different values is refused. Firmware
parameters with no emulated counterpart (the ``*Kff`` feed-forward gains,
filter switches, ``yawMaxDelta``) are not listed, and the emulated gains the
firmware fixes at compile time (the 20 Hz filter cutoffs, the integration
limits of pid.h) have no firmware name.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Mapping

from firmware_model.crazyflie.controllers import CONTROLLERS

# controller -> firmware parameter name -> emulated gain name (Gain.name of that controller).
FIRMWARE_PARAMS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    name: MappingProxyType({fw.name: fw.gain for fw in spec.firmware}) for name, spec in CONTROLLERS.items()
})


def firmware_names(controller: str, gain: str) -> tuple[str, ...]:
    """Return the firmware parameter names (group.name) that hold ``gain`` of ``controller``, in TOC order.

    Empty when the gain has no firmware parameter or ``controller`` is unknown.
    """
    spec = CONTROLLERS.get(controller)
    return tuple(fw.name for fw in spec.firmware if fw.gain == gain) if spec else ()
