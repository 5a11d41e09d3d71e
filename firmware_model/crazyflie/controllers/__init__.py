"""The controller registry: name -> ControllerSpec. A new controller is a new module registered here.

Its name is added to ``firmware_model.options.Controller`` (the CLI's choices);
the registry refuses to load when the two disagree, or when two controllers
share a gain name (gains are vehicle parameters: one name, one value), or when a
firmware parameter names no gain of its controller or is listed twice.

Every controller module provides the same interface (see ``pid.py``):

- ``NAME`` (str), ``USES_FEEDFORWARD`` (bool), ``GAINS`` (tuple of ``Gain``),
  ``FIRMWARE`` (tuple of ``FirmwareParam``: the firmware parameters holding those
  gains, in the firmware's TOC order), ``STATE_SIZE`` (int, float64 slots of
  controller memory);
- ``control(tick, sp, est, g, s, ctl)``: numba-compiled, called once per 1 kHz
  physics tick (it runs its own loop rates from ``tick``, as the firmware's
  RATE_DO_EXECUTE); reads the setpoint ``sp`` (commander.SP_*), the estimate
  ``est`` (estimate.E_*), the gains ``g`` (in GAINS order, then the firmware
  release's law flags, release.L_*: ``ControllerSpec.gain_array``), updates its memory
  ``s`` and writes the firmware's control_t into ``ctl`` (mixer.CTL_*), which
  holds between the controller's updates;
- ``reset(g, s, est)``: numba-compiled, fresh memory at estimate ``est``;
- ``run_ticks(n, dt, arrays)`` and ``run_track(...)``: two cached entry points
  that hand this module's ``control`` to the generic loop of kernel.py as a
  first-class function (why per module: kernel.py's docstring), made by the
  line ``run_ticks, run_track = kernel.bind(sys.modules[__name__])``.

The loop is thus specialised per controller with no branch on names.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from firmware_model.crazyflie.controllers import lee, mellinger, pid
from firmware_model.crazyflie.gains import FirmwareParam, Gain
from firmware_model.crazyflie.release import Release, check_controller
from firmware_model.options import Controller
from trajectories.errors import parse_choice


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller: its compiled functions, gains and memory size."""

    name: str
    uses_feedforward: bool  # False: velocity/acceleration of a setpoint are ignored (pid)
    gains: tuple[Gain, ...]
    firmware: tuple[FirmwareParam, ...]  # the firmware parameters holding ``gains``, in TOC order
    state_size: int
    control: Any  # numba dispatchers, see the module docstring
    reset: Any
    run_ticks: Any
    run_track: Any

    def default_gains(self, rel: Release | None = None) -> np.ndarray:
        """Return the default gain array (float64, in ``gains`` order) of release ``rel`` (None: 2026.08)."""
        over = {} if rel is None else rel.gain_defaults
        return np.array([over.get(g.name, g.default) for g in self.gains], dtype=np.float64)

    def gain_array(self, rel: Release, gains: np.ndarray | None = None) -> np.ndarray:
        """Return the array the compiled controller reads: ``gains`` (default: ``rel``'s), then ``rel``'s law flags.

        InputError when this controller is not in release ``rel``.
        """
        check_controller(rel, self.name)
        g = self.default_gains(rel) if gains is None else np.asarray(gains, dtype=np.float64)
        return np.concatenate([g, np.array(rel.law_flags(), dtype=np.float64)])


def _spec(module: ModuleType) -> ControllerSpec:
    return ControllerSpec(module.NAME, module.USES_FEEDFORWARD, module.GAINS, module.FIRMWARE, module.STATE_SIZE,
                          module.control, module.reset, module.run_ticks, module.run_track)


def _registry(modules: tuple[ModuleType, ...]) -> dict[str, ControllerSpec]:
    """Return name -> spec; ValueError when the names are not ``Controller``'s, two gains share a name or a
    firmware parameter is listed twice or holds no gain of its controller."""
    specs = {m.NAME: _spec(m) for m in modules}
    if tuple(specs) != tuple(c.value for c in Controller):
        raise ValueError(f"controller modules {tuple(specs)} do not match firmware_model.options.Controller")
    owner: dict[str, str] = {}
    for name, spec in specs.items():
        for gain in spec.gains:
            if gain.name in owner:
                raise ValueError(f"gain name {gain.name!r} of {name} is already {owner[gain.name]}'s")
            owner[gain.name] = name
        _check_firmware(spec)
    return specs


def _check_firmware(spec: ControllerSpec) -> None:
    gains = {g.name for g in spec.gains}
    seen: set[str] = set()
    for fw in spec.firmware:
        if fw.gain not in gains:
            raise ValueError(f"{spec.name}: firmware parameter {fw.name} holds unknown gain {fw.gain!r}")
        if fw.name in seen:
            raise ValueError(f"{spec.name}: firmware parameter {fw.name} is listed twice")
        seen.add(fw.name)


CONTROLLERS: dict[str, ControllerSpec] = _registry((pid, mellinger, lee))


def get_controller(name: str, where: str = "--controller") -> ControllerSpec:
    """Return the registered controller ``name``; InputError naming ``where`` otherwise."""
    return CONTROLLERS[parse_choice(Controller, name, where, "controller").value]
