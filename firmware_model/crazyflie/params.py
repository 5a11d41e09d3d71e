"""Physical parameters of the emulated Crazyflie 2.x: a frozen, typed object whose every number cites its source.

The compiled kernel reads them from a flat float64 array (``to_array``) whose
layout is given by the ``P_*`` indices below; nothing else in the tree indexes
that array.

Mass: the paper quotes the bare Crazyflie's 27 g; the firmware constant
CF_MASS (platform_defaults_cf2.h) is 29 g, and a vehicle flown under motion
capture carries markers (builds weigh 27-34 g, DESIGN.md). The default here is
the firmware's 29 g: it is what the firmware's controllers assume (gains
``CF_MEL_MASS``, ``CF_LEE_MASS``), so the emulated vehicle and its controller
agree, as on a correctly configured real one (T/W = 0.48 N / (0.029 kg g) = 1.69).
Set ``[vehicle] mass = 0.027`` for the paper's bare vehicle: then the model
mismatch shows (Lee has no position integrator and holds ~10 cm high).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from firmware_model.crazyflie import jitcache
from trajectories.errors import InputError

# Every compiled module imports this one (directly or via dynamics/mixer), so this runs
# before numba loads anything of the package from its disk cache.
jitcache.ensure_fresh()

# PWM range of a motor command (uint16), crazyflie-firmware power_distribution_quadrotor.c (UINT16_MAX).
PWM_MAX = 65535.0

# Indices into the flat parameter array (to_array); the kernel's only view of this object.
P_MASS, P_G, P_ARM, P_IXX, P_IYY, P_IZZ, P_GAMMA, P_KF = range(8)
P_FMAX, P_FMIN, P_TAU, P_DRAG_XY, P_DRAG_Z, P_C0, P_C1, P_C2, P_GROUND = range(8, 17)
P_SIZE = 17


@dataclass(frozen=True)
class CrazyflieParams:
    """Crazyflie 2.x rigid body, rotors and motors (SI units; sources per field)."""

    mass: float = 0.029  # kg; CF_MASS, platform_defaults_cf2.h (the paper's bare vehicle: 0.027)
    g: float = 9.81  # m/s^2; firmware GRAVITY_MAGNITUDE (math3d.h / stabilizer_types)
    arm_length: float = 0.046  # m, centre to rotor; ARM_LENGTH, platform_defaults_cf2.h
    ixx: float = 16.571710e-6  # kg m^2; Förster 2015 system ID (also controller_lee.c J)
    iyy: float = 16.655602e-6  # kg m^2; Förster 2015
    izz: float = 29.261652e-6  # kg m^2; Förster 2015
    thrust_to_torque: float = 0.005964552  # m, gamma = k_m / k_f (paper eq. 3); Förster 2015
    k_f: float = 2.3e-8  # N/(rad/s)^2, F_i = k_f w_i^2 (paper eq. 1); rotorpy crazyflie_params (from Förster 2015)
    max_thrust_per_motor: float = 0.12  # N; THRUST_MAX, platform_defaults_cf2.h (battery-compensated cap)
    min_thrust_per_motor: float = 0.012817578393224994  # N; THRUST_MIN: below it motors.c outputs 0 V
    motor_tau: float = 0.072  # s, first-order rotor-speed lag; rotorpy tau_m (Eschmann et al. 2024 sys-ID)
    drag_xy: float = 0.0  # N/(m/s), optional linear body drag; 0 = the paper's eqs. (1)-(2), no drag
    drag_z: float = 0.0  # N/(m/s), optional linear body drag along the thrust axis
    # Motor command (PWM 0..65535) -> thrust: f = c0 + c1 pwm + c2 pwm^2 (N). Default: the firmware's
    # battery-compensated map, thrust = pwm/65535 * THRUST_MAX (motors.c motorsCompensateBatteryVoltage,
    # CONFIG_ENABLE_THRUST_BAT_COMPENSATED default y). forster2015() gives Förster's uncompensated fit.
    thrust_c0: float = 0.0  # N
    thrust_c1: float = 0.12 / PWM_MAX  # N per PWM count
    thrust_c2: float = 0.0  # N per PWM count^2
    ground_z: float = 0.0  # m, floor height in the lab frame (z up)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"[vehicle].{f.name}: must be a finite number, got {v!r}")
        positive = ("mass", "g", "arm_length", "ixx", "iyy", "izz", "k_f", "max_thrust_per_motor", "motor_tau")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise InputError(f"[vehicle].{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("drag_xy", "drag_z", "min_thrust_per_motor", "thrust_to_torque"):
            if getattr(self, name) < 0.0:
                raise InputError(f"[vehicle].{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in ("drag_xy", "drag_z"):
            # Explicit integration at 1 kHz needs drag * dt / mass << 1; a Crazyflie's is ~0.01 N/(m/s).
            if getattr(self, name) >= 1.0:
                raise InputError(f"[vehicle].{name}: must be below 1 N/(m/s), got {getattr(self, name)!r}")
        if self.min_thrust_per_motor >= self.max_thrust_per_motor:
            raise InputError("[vehicle].min_thrust_per_motor: must be below max_thrust_per_motor")

    # --- derived figures (for the safety envelope check) -------------------------------------
    @property
    def max_thrust(self) -> float:
        """Return the total thrust of four motors at their cap (N)."""
        return 4.0 * self.max_thrust_per_motor

    @property
    def thrust_to_weight(self) -> float:
        """Return max thrust over weight (dimensionless); 1.69 for 29 g at 0.12 N per motor."""
        return self.max_thrust / (self.mass * self.g)

    @property
    def max_tilt_deg(self) -> float:
        """Return the largest tilt (deg) at which full thrust still holds altitude: acos(1 / (T/W))."""
        tw = self.thrust_to_weight
        return math.degrees(math.acos(1.0 / tw)) if tw > 1.0 else 0.0

    @property
    def max_rotor_speed(self) -> float:
        """Return the rotor speed at the thrust cap (rad/s)."""
        return math.sqrt(self.max_thrust_per_motor / self.k_f)

    # --- construction -------------------------------------------------------------------------
    def with_overrides(self, mapping: Mapping[str, object], where: str = "[vehicle]") -> CrazyflieParams:
        """Return a copy with the fields of ``mapping`` replaced; InputError naming ``where.key`` otherwise."""
        names = {f.name for f in dataclasses.fields(self)}
        changes: dict[str, float] = {}
        for key, value in mapping.items():
            if key not in names:
                raise InputError(f"{where}.{key}: unknown vehicle parameter (have: {', '.join(sorted(names))})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"{where}.{key}: must be a finite number, got {value!r}")
            changes[key] = float(value)
        try:
            return dataclasses.replace(self, **changes)
        except InputError as exc:
            raise InputError(str(exc).replace("[vehicle]", where, 1)) from None

    def to_array(self) -> np.ndarray:
        """Return the flat float64 parameter array the compiled kernel reads (layout ``P_*``)."""
        p = np.zeros(P_SIZE)
        p[P_MASS], p[P_G], p[P_ARM] = self.mass, self.g, self.arm_length
        p[P_IXX], p[P_IYY], p[P_IZZ] = self.ixx, self.iyy, self.izz
        p[P_GAMMA], p[P_KF] = self.thrust_to_torque, self.k_f
        p[P_FMAX], p[P_FMIN], p[P_TAU] = self.max_thrust_per_motor, self.min_thrust_per_motor, self.motor_tau
        p[P_DRAG_XY], p[P_DRAG_Z] = self.drag_xy, self.drag_z
        p[P_C0], p[P_C1], p[P_C2] = self.thrust_c0, self.thrust_c1, self.thrust_c2
        p[P_GROUND] = self.ground_z
        return p


def crazyflie2() -> CrazyflieParams:
    """Return the default Crazyflie 2.x parameters (CF_MASS 29 g, the firmware's thrust map)."""
    return CrazyflieParams()


def forster2015() -> CrazyflieParams:
    """Return Crazyflie 2.0 parameters with Förster's uncompensated PWM->thrust fit.

    f = 2.130295e-11 p^2 + 1.032633e-6 p + 5.484560e-4 (N, p in PWM counts).

    Förster 2015, "System identification of the Crazyflie 2.0 nano quadrocopter", ETH BA thesis;
    the cap at 0.12 N per motor still applies.
    """
    return CrazyflieParams(thrust_c0=5.484560e-4, thrust_c1=1.032633e-6, thrust_c2=2.130295e-11)
