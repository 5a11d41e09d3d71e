"""Firmware releases by their tags: the law variants and defaults that change numbers between them.

``[vehicle] firmware = "<tag>"`` picks one (default ``DEFAULT_RELEASE``, the
release firmware_model was written from: crazyflie-firmware 2a18fc2 descends
from 2026.08). Each entry below comes from diffing the tag's controller, pid,
power-distribution, stabilizer and motor sources against 2026.08; only the
differences reachable by the emulated setpoints (position, level-out, stop) are
listed, each with its file:line in the tag. The kernel sees a release as
numbers: ``law_flags`` (appended to a controller's gain array, see
controllers/__init__.py) and the battery fields of params.to_array.

What 2023.02 (the paper's generation) does differently, 2026.08 in brackets:

- pid.c:69 pidUpdate: derivative of the *error*, ``(e - e_prev) / dt`` [utils/src/pid.c:82,
  of the measurement, ``-(y - y_prev) / dt``, no derivative kick]; yaw: the error wrapped to
  +-180 by attitude_pid_controller.c:169-175 (pidSetError), its difference not wrapped.
- pid.c:133-139 pidReset zeroes the previous error [utils/src/pid.c:154 sets the previous
  measurement to the current state]; the 2-pole derivative filters are not reset.
- controller_pid.c:56-163: no reset on a setpoint mode change [controller/controller_pid.c:81-82
  setpointModeChanged -> controllerPidReinitialize]; at zero thrust (:157-158) the PIDs are
  reset but not the filters nor the roll/pitch setpoints [:175 controllerPidReinitialize].
- stabilizer.c:220 batteryCompensation: the raw battery voltage [stabilizer.c:211, low-passed,
  0.01 per tick]; motors.c:175-203 motorsCompensateBatteryVoltage: a quadratic fit of the
  voltage for a thrust in grams on a 60 g scale, ``v = -0.0006239 t^2 + 0.088 t``,
  ``t = ratio / 65536 * 60`` [the inverse of the VMOTOR2THRUST cubic, THRUST_MAX
  scale, 0 below THRUST_MIN, motors.c:180-215]; below 2 V the ratio passes uncompensated [0].
- controller_mellinger.c:50 ``.mass = CF_MASS`` with physicalConstants.h:52 CF_MASS
  0.027 kg [platform_defaults_cf2.h 0.029 kg].
- kalman_core/mm_pose.c:43: the attitude residual ``qinv(q_ekf) * q_measured`` [mm_pose.c:43
  ``q_measured * qinv(q_ekf)``]; the rest of the Kalman estimator is the same (the 2026.08 drag
  terms are 0 on the cf2).
- controller_lee.c does not exist (added by 0640f1c2, 2023-10-24), so lee is refused;
  powerDistributionForceTorque (its only user) is not modelled for 2023.02.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from trajectories.errors import InputError


class PidDerivative(str, Enum):
    """What pid.c pidUpdate differentiates."""

    ERROR = "error"  # (e - e_prev) / dt: a setpoint step kicks the D term
    MEASUREMENT = "measurement"  # -(y - y_prev) / dt


class BatteryLaw(str, Enum):
    """motorsCompensateBatteryVoltage's thrust -> motor voltage law."""

    QUADRATIC_60G = "quadratic_60g"  # volts = -0.0006239 t^2 + 0.088 t, t in g of a 60 g scale
    VMOTOR_CUBIC = "vmotor_cubic"  # the inverse of the VMOTOR2THRUST cubic, THRUST_MAX scale


@dataclass(frozen=True)
class Release:
    """One crazyflie-firmware release: the law variants and defaults that differ between releases."""

    tag: str  # git tag of bitcraze/crazyflie-firmware
    pid_derivative: PidDerivative
    pid_reset_on_mode_change: bool  # controllerPidReinitialize when setpoint.mode changes
    pid_reset_filters: bool  # a PID reset also restarts the derivative filters and the roll/pitch setpoints
    battery_law: BatteryLaw
    battery_filter: float  # per-tick low-pass gain on the battery voltage (1.0: none)
    controllers: tuple[str, ...]  # the controllers of the emulated set this release has
    gain_defaults: dict[str, float] = field(default_factory=dict)  # gain -> default where it differs from 2026.08
    # mm_pose.c's attitude residual: q_measured * q_ekf^-1 (True) or q_ekf^-1 * q_measured (kalman.py update_pose)
    pose_residual_measured_first: bool = True

    def law_flags(self) -> tuple[float, ...]:
        """Return the flags the compiled controllers read after their gains (layout ``L_*``)."""
        return (1.0 if self.pid_derivative is PidDerivative.ERROR else 0.0,
                1.0 if self.pid_reset_on_mode_change else 0.0,
                1.0 if self.pid_reset_filters else 0.0)


# Law-flag offsets after a controller's gains (controllers/__init__.py ControllerSpec.gain_array).
L_PID_D_ON_ERROR, L_PID_RESET_ON_MODE, L_PID_RESET_FILTERS = range(3)
L_SIZE = 3

RELEASES: dict[str, Release] = {
    "2026.08": Release(
        tag="2026.08", pid_derivative=PidDerivative.MEASUREMENT,  # src/utils/src/pid.c:82
        pid_reset_on_mode_change=True,  # src/modules/src/controller/controller_pid.c:66-71, 81-82
        pid_reset_filters=True,  # controller/controller_pid.c:43-50 controllerPidReinitialize, :175
        battery_law=BatteryLaw.VMOTOR_CUBIC,  # src/drivers/src/motors.c:180-215
        battery_filter=0.01,  # src/modules/src/stabilizer.c:211 b = 0.01f
        controllers=("pid", "mellinger", "lee"),
    ),
    "2023.02": Release(
        tag="2023.02", pid_derivative=PidDerivative.ERROR,  # src/modules/src/pid.c:69 (e - prevError) / dt
        pid_reset_on_mode_change=False,  # src/modules/src/controller_pid.c:56-163 (no mode check)
        pid_reset_filters=False,  # controller_pid.c:157-158 ResetAllPID only; pid.c:133-139 pidReset
        battery_law=BatteryLaw.QUADRATIC_60G,  # src/drivers/src/motors.c:190-198
        battery_filter=1.0,  # src/modules/src/stabilizer.c:220 supplyVoltage = pmGetBatteryVoltage()
        controllers=("pid", "mellinger"),  # controller_lee.c: added by 0640f1c2 (2023-10-24)
        gain_defaults={"CF_MEL_MASS": 0.027},  # controller_mellinger.c:50, utils/interface/physicalConstants.h:52
        pose_residual_measured_first=False,  # src/modules/src/kalman_core/mm_pose.c:43
    ),
}
DEFAULT_RELEASE = "2026.08"


def release(tag: object, where: str = "[vehicle].firmware") -> Release:
    """Return the release of tag ``tag`` (a key of ``RELEASES``); InputError naming ``where`` otherwise."""
    if not isinstance(tag, str) or tag not in RELEASES:
        raise InputError(f"{where}: unsupported firmware release {tag!r} (supported: {', '.join(sorted(RELEASES))})")
    return RELEASES[tag]


def check_controller(rel: Release, controller: str, where: str = "controller") -> None:
    """Raise InputError naming ``where`` when ``controller`` is not in release ``rel``."""
    if controller not in rel.controllers:
        raise InputError(f"{where} {controller}: not in crazyflie-firmware {rel.tag} ([vehicle] firmware; "
                         f"its controllers: {', '.join(rel.controllers)})")
