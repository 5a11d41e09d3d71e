"""Vehicle mass vs the controller's model mass: which parameter it is, and what a mismatch costs (`hil check`).

The emulated vehicle weighs ``[vehicle] mass`` (CrazyflieParams.mass); the
mellinger and lee controllers carry their own model mass (``ctrlMel.mass``,
``ctrlLee.mass``; default CF_MASS, 29 g, as the firmware's g_self structs),
set only from the controller's gains (GAINS.toml / ``--gains``). Neither
follows the other, as on a real Crazyflie: a 32 g build (markers, a deck)
flies with its controller still assuming 29 g unless someone sets the
parameter. Mellinger's z integrator makes up only ``i_range_z * ki_z`` of the
missing feedforward thrust, so the vehicle sags.

`mass_check` compares the two and, when they differ by more than
``TOLERANCE_KG``, prices it: the trial flown twice on the batch path
(`simulate_plan`, position mode), once with the controller mass as configured
and once with it set to the vehicle's, scored by MSE on x and z.

pid has no mass parameter: its hover thrust is ``posCtlPid.thrustBase`` (PWM,
not a weight) and its z velocity integrator holds the rest, so nothing is
compared for pid (``MassCheck.parameter`` None, a note in the JSON).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.firmware_params import FIRMWARE_PARAMS
from firmware_model.crazyflie.release import release
from hil.batch.simulate import simulate_plan, vehicle_params
from hil.replay.plan import build_plan
from hil.scoring.metrics import mse
from safety.profile import LabProfile

TOLERANCE_KG = 0.001  # kg: a difference up to 1 g is not warned about
MASS_GAINS = {"mellinger": "CF_MEL_MASS", "lee": "CF_LEE_MASS"}  # controller -> its model-mass gain
PID_NOTE = ("pid has no mass parameter: posCtlPid.thrustBase (PWM) is its hover thrust and its z velocity "
            "integrator holds the rest; not compared")
AXES = {"x": 0, "z": 2}


@dataclass(frozen=True)
class MassCheck:
    """The vehicle's mass against one controller's model mass, and (when they differ) what it costs."""

    controller: str
    vehicle_kg: float  # kg, [vehicle] mass
    parameter: str | None  # the firmware parameter (ctrlMel.mass); None: the controller has none (pid)
    controller_kg: float | None  # kg, the parameter's value as configured
    configured: str  # where controller_kg came from: the gains file, or "default CF_MASS"
    mse_configured: Mapping[str, float] | None = None  # m^2 per axis, controller mass as configured
    mse_matched: Mapping[str, float] | None = None  # m^2 per axis, controller mass = vehicle mass

    @property
    def differs(self) -> bool:
        """True when the two masses differ by more than TOLERANCE_KG (a warning)."""
        return self.controller_kg is not None and abs(self.vehicle_kg - self.controller_kg) > TOLERANCE_KG + 1e-12

    def ratio(self, axis: str) -> float | None:
        """Return MSE as configured / MSE matched on ``axis`` (None when not simulated or matched MSE is 0)."""
        if self.mse_configured is None or self.mse_matched is None or self.mse_matched[axis] <= 0.0:
            return None
        return self.mse_configured[axis] / self.mse_matched[axis]

    def as_dict(self) -> dict[str, Any]:
        """Return the JSON record (``hil check --json`` field ``mass``)."""
        out: dict[str, Any] = {"controller": self.controller, "vehicle_kg": self.vehicle_kg,
                               "parameter": self.parameter, "controller_kg": self.controller_kg,
                               "configured": self.configured, "warning": self.differs}
        if self.parameter is None:
            out["note"] = PID_NOTE
        out["mse_configured"] = None if self.mse_configured is None else dict(self.mse_configured)
        out["mse_matched"] = None if self.mse_matched is None else dict(self.mse_matched)
        out["ratio"] = None if self.mse_configured is None else {a: self.ratio(a) for a in AXES}
        return out

    def warning(self, trajectory: str) -> str:
        """Return the one-line warning (stderr) of a mismatch; '' when the masses agree."""
        if not self.differs:
            return ""
        assert self.controller_kg is not None  # differs holds only with a controller mass
        line = (f"warning: [vehicle] mass {self.vehicle_kg * 1e3:.1f} g but {self.controller}'s {self.parameter} is "
                f"{self.controller_kg * 1e3:.1f} g ({self.configured})")
        if self.mse_configured is None or self.mse_matched is None:
            return line + f"; set {self.parameter} = {self.vehicle_kg:g} in the [{self.controller}] table of --gains"
        costs = ", ".join(
            f"{a} MSE {_ratio(self.ratio(a))} ({self.mse_configured[a] * 1e3:.4f} vs {self.mse_matched[a] * 1e3:.4f}"
            f" x1e-3 m^2)" for a in ("z", "x"))
        return (line + f": simulated {trajectory} as configured vs matched: {costs}; "
                f"set {self.parameter} = {self.vehicle_kg:g} in the [{self.controller}] table of --gains")


def _ratio(r: float | None) -> str:
    return "n/a" if r is None else f"{r:.2f}x"


def parameter_name(controller: str, gain: str) -> str:
    """Return the firmware parameter name of emulated gain ``gain`` of ``controller`` (e.g. ctrlMel.mass)."""
    return next(fw for fw, g in FIRMWARE_PARAMS[controller].items() if g == gain)


def mass_check(traj: Any, profile: LabProfile, controller: str, gains: Mapping[str, float],
               gains_source: str | None = None, simulate: bool = True) -> MassCheck:
    """Return the MassCheck of ``controller`` (gains: emulated name -> value) flying ``traj`` with ``profile``.

    When the masses differ by more than TOLERANCE_KG and ``simulate`` is true,
    the trial is flown both ways on the batch path and scored.
    """
    params = vehicle_params(profile)
    vehicle_kg = float(params.mass)
    gain = MASS_GAINS.get(controller)
    if gain is None:
        return MassCheck(controller, vehicle_kg, None, None, "")
    spec = CONTROLLERS[controller]  # the default of the profile's firmware release (2023.02's Mellinger: 27 g)
    default = float(spec.default_gains(release(params.firmware))[[g.name for g in spec.gains].index(gain)])
    configured = f"from {gains_source}" if gain in gains else "default CF_MASS"
    check = MassCheck(controller, vehicle_kg, parameter_name(controller, gain), float(gains.get(gain, default)),
                      configured)
    if not check.differs or not simulate:
        return check
    plan = build_plan(traj, profile, feedforward=False, controller=controller)
    scores = {}
    for label, g in (("configured", dict(gains)), ("matched", dict(gains) | {gain: vehicle_kg})):
        pos = simulate_plan(plan, profile, controller, gains=g).pos
        scores[label] = {a: mse(plan.ref[:, k], pos[:, k]) for a, k in AXES.items()}
    return MassCheck(check.controller, vehicle_kg, check.parameter, check.controller_kg, configured,
                     mse_configured=scores["configured"], mse_matched=scores["matched"])
