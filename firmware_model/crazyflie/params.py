"""Physical parameters of the emulated Crazyflie 2.x: a frozen, typed object whose every number cites its source.

The compiled kernel reads them from a flat float64 array (``to_array``) whose
layout is given by the ``P_*`` indices below; nothing else in the tree indexes
that array.

Mass: the paper quotes the bare Crazyflie's 27 g; the firmware constant
CF_MASS (platform_defaults_cf2.h) is 29 g, and a vehicle flown under motion
capture carries markers (builds weigh 27-34 g). The default here is
the firmware's 29 g, what the firmware's controllers assume by default. The
controllers' model mass is a separate setting, as on the real vehicle: the
gains ``CF_MEL_MASS`` / ``CF_LEE_MASS`` (firmware ``ctrlMel.mass`` /
``ctrlLee.mass``, set by GAINS.toml), which a ``[vehicle] mass`` override does
not change; `hil check` warns when they differ by more than 1 g (hil.batch.mass).

Motors: the firmware compensates the battery before it caps (mixer.py), so a
motor's ceiling is the VMOTOR2THRUST fit at the battery voltage and the top
8-bit duty (0.191 N at 3.7 V with 2.1+ propellers, T/W 2.69 at 29 g), not
THRUST_MAX (0.12 N, the scale of a compensated command).

Variants (``VARIANTS``, ``[vehicle] model``): cf2.1+ (default, the firmware's
default build), cf2.1 and cf2.0 (legacy propellers); docs/fidelity.md compares them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_model.crazyflie import jitcache
from firmware_model.crazyflie.decks import validate_decks
from firmware_model.crazyflie.release import DEFAULT_RELEASE, BatteryLaw, release
from trajectories.errors import InputError

# Every compiled module imports this one (directly or via dynamics/mixer), so this runs
# before numba loads anything of the package from its disk cache.
jitcache.ensure_fresh()

# PWM range of a motor command (uint16), crazyflie-firmware power_distribution_quadrotor.c (UINT16_MAX).
PWM_MAX = 65535.0
# motors.h MOTORS_PWM_BITS: motorsSetRatio hands the motor timer ratio >> (16 - 8); the timer's
# duty is that 8-bit count (MOTORS_PWM_PERIOD 255). The VMOTOR2THRUST fits define the motor
# voltage as v_battery * ratio / 65535, so the quantised ratio is (ratio >> 8) << 8.
PWM_BITS = 8
PWM_TOP = float(((1 << PWM_BITS) - 1) << (16 - PWM_BITS))  # 65280: the largest ratio the timer outputs
# stabilizer.c batteryCompensation: supplyVoltage += 0.01 (pmGetBatteryVoltage() - supplyVoltage) each tick
# (2026.08; release.py has the releases without the filter).
BATTERY_FILTER = 0.01

# Indices into the flat parameter array (to_array); the kernel's only view of this object.
P_MASS, P_G, P_ARM, P_IXX, P_IYY, P_IZZ, P_GAMMA, P_KF = range(8)
P_FMAX, P_FMIN, P_TAU, P_DRAG_XY, P_DRAG_Z, P_V0, P_V1, P_V2, P_GROUND = range(8, 17)
P_V3, P_TMAX, P_VBAT, P_TAU_DOWN = range(17, 21)
# The inverse of the VMOTOR2THRUST cubic (motorsCompensateBatteryVoltage) in constants computed once:
# p = -v2 / (3 v3), q = Q0 + Q1 thrust, r - p^2 and its cube.
P_INV_P, P_INV_Q0, P_INV_Q1, P_INV_RP, P_INV_RP3 = range(21, 26)
# The rotor lag factors 1 - exp(-dt / tau), filled by dynamics_step for the dt it is called with.
P_ALPHA_DT, P_ALPHA_UP, P_ALPHA_DOWN = range(26, 29)
# The firmware release's battery handling (release.py): the per-tick low-pass gain, and 1.0 for the
# 2023.02 quadratic 60 g compensation law (0.0: the VMOTOR2THRUST inverse).
P_BAT_FILTER, P_BAT_QUADRATIC = range(29, 31)
P_SIZE = 31

# Sources of the per-build constants (crazyflie-firmware, commit in tests/data/firmware_golden_2026.08_meta.json).
_PD = "platform_defaults_cf2.h"


# Physical bounds on the fields a [vehicle] table may set: far above any quadrotor this
# model can stand for (a Crazyflie is 0.03 kg, 0.05 m, 0.15 N per motor), low enough that every
# product the 1 kHz dynamics form stays finite.
_PHYSICAL_MAX = {
    "mass": (10.0, "kg"), "g": (20.0, "m/s^2"), "arm_length": (2.0, "m"), "ixx": (10.0, "kg m^2"),
    "iyy": (10.0, "kg m^2"), "izz": (10.0, "kg m^2"), "thrust_to_torque": (1.0, "m"), "k_f": (1e-2, "N/(rad/s)^2"),
    "thrust_max": (200.0, "N"), "motor_tau": (10.0, "s"), "motor_tau_down": (10.0, "s"), "ground_z": (1000.0, "m"),
}
# And far below: a positive but subnormal mass (5e-324 kg) passes "> 0" yet makes the weight 0 N
# and every thrust-to-weight ratio infinite. The smallest vehicle these bounds admit is 30x lighter
# and 10x smaller than a Crazyflie.
_PHYSICAL_MIN = {
    "mass": (1e-3, "kg"), "g": (1.0, "m/s^2"), "arm_length": (5e-3, "m"), "ixx": (1e-9, "kg m^2"),
    "iyy": (1e-9, "kg m^2"), "izz": (1e-9, "kg m^2"), "k_f": (1e-12, "N/(rad/s)^2"), "thrust_max": (1e-3, "N"),
    "motor_tau": (1e-4, "s"), "motor_tau_down": (1e-4, "s"),
}


@dataclass(frozen=True)
class CrazyflieParams:
    """Crazyflie 2.x rigid body, rotors and motors (SI units; sources per field). Default: the CF2.1+ build."""

    mass: float = 0.029  # kg; CF_MASS, platform_defaults_cf2.h (the paper's bare vehicle: 0.027)
    g: float = 9.81  # m/s^2; firmware GRAVITY_MAGNITUDE (math3d.h / stabilizer_types)
    arm_length: float = 0.046  # m, centre to rotor; ARM_LENGTH, platform_defaults_cf2.h
    ixx: float = 16.571710e-6  # kg m^2; Förster 2015 system ID (also controller_lee.c J)
    iyy: float = 16.655602e-6  # kg m^2; Förster 2015
    izz: float = 29.261652e-6  # kg m^2; Förster 2015
    # m, gamma = k_m / k_f (paper eq. 3): THRUST2TORQUE of the CONFIG_CRAZYFLIE_21_PLUS build (platform_defaults_cf2.h);
    # the same constant in the mixer (powerDistributionForceTorque) and in the rigid body.
    thrust_to_torque: float = 0.0069928948992470565
    k_f: float = 2.3e-8  # N/(rad/s)^2, F_i = k_f w_i^2 (paper eq. 1); rotorpy crazyflie_params (from Förster 2015)
    # N per motor at ratio 65535 of the compensated command; THRUST_MAX, platform_defaults_cf2.h
    thrust_max: float = 0.12
    thrust_min: float = 0.012817578393224994  # N; THRUST_MIN: below it motorsCompensateBatteryVoltage outputs 0
    # Motor voltage (V) -> thrust (N): f = v0 + v1 v + v2 v^2 + v3 v^3; VMOTOR2THRUST0..3 of the 2.1+ build
    # (platform_defaults_cf2.h; Bitcraze 2025, "keeping thrust consistent as the battery drains", firmware #1526).
    vmotor2thrust0: float = -0.02476537915958403
    vmotor2thrust1: float = 0.06523793527519485
    vmotor2thrust2: float = -0.026792504967750107
    vmotor2thrust3: float = 0.006776789303971145
    battery_voltage: float = 3.7  # V under load; a LiPo "3.7 V mid-charge" (motors.c comment), 4.2 full, 3.0 empty
    # s, first-order rotor lag, spin-up / spin-down: Förster 2015 identification as used by CrazyS
    # (Silano et al. 2018, crazyflie2.xacro timeConstantUp 0.0125, timeConstantDown 0.025).
    motor_tau: float = 0.0125
    motor_tau_down: float = 0.025
    drag_xy: float = 0.0  # N/(m/s), optional linear body drag; 0 = the paper's eqs. (1)-(2), no drag
    drag_z: float = 0.0  # N/(m/s), optional linear body drag along the thrust axis
    ground_z: float = 0.0  # m, floor height in the lab frame (z up)
    # crazyflie-firmware release flown, by its tag (release.RELEASES): its controllers' laws, gain defaults
    # and battery compensation; the body above is the vehicle's, whatever it runs.
    firmware: str = DEFAULT_RELEASE

    def __post_init__(self) -> None:
        release(self.firmware)
        for f in dataclasses.fields(self):
            if f.name == "firmware":
                continue
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"[vehicle].{f.name}: must be a finite number, got {v!r}")
        positive = ("mass", "g", "arm_length", "ixx", "iyy", "izz", "k_f", "thrust_max", "motor_tau",
                    "motor_tau_down", "battery_voltage")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise InputError(f"[vehicle].{name}: must be > 0, got {getattr(self, name)!r}")
        for name in ("drag_xy", "drag_z", "thrust_min", "thrust_to_torque"):
            if getattr(self, name) < 0.0:
                raise InputError(f"[vehicle].{name}: must be >= 0, got {getattr(self, name)!r}")
        for name in ("drag_xy", "drag_z"):
            # Explicit integration at 1 kHz needs drag * dt / mass << 1; a Crazyflie's is ~0.01 N/(m/s).
            if getattr(self, name) >= 1.0:
                raise InputError(f"[vehicle].{name}: must be below 1 N/(m/s), got {getattr(self, name)!r}")
        for name, (high, unit) in _PHYSICAL_MAX.items():
            if abs(getattr(self, name)) > high:  # beyond these a typo (mass = 1e300) overflows the dynamics
                raise InputError(f"[vehicle].{name}: must be at most {high:g} {unit} in magnitude, got "
                                 f"{getattr(self, name)!r}")
        for name, (low, unit) in _PHYSICAL_MIN.items():
            if getattr(self, name) < low:
                raise InputError(f"[vehicle].{name}: must be at least {low:g} {unit}, got {getattr(self, name)!r}")
        if self.thrust_min >= self.thrust_max:
            raise InputError("[vehicle].thrust_min: must be below thrust_max")
        if not 2.0 <= self.battery_voltage <= 4.35:
            # motorsCompensateBatteryVoltage outputs 0 below 2 V (a damaged battery); a LiPo cell ends at 4.2-4.35 V.
            raise InputError(f"[vehicle].battery_voltage: must be in [2, 4.35] V, got {self.battery_voltage!r}")
        if self.max_thrust_per_motor <= self.thrust_min:
            raise InputError("[vehicle].vmotor2thrust*: the motor gives no thrust at full battery voltage")

    # --- derived figures (for the safety envelope check) -------------------------------------
    def motor_thrust_at(self, volts: float) -> float:
        """Return one motor's thrust (N) at motor voltage ``volts``: the VMOTOR2THRUST cubic, floored at 0."""
        v = volts
        f = self.vmotor2thrust0 + v * (self.vmotor2thrust1 + v * (self.vmotor2thrust2 + v * self.vmotor2thrust3))
        return max(f, 0.0)

    @property
    def max_thrust_per_motor(self) -> float:
        """Return one motor's ceiling (N): the top 8-bit PWM at ``battery_voltage`` (0.19 N at 3.7 V, 2.1+)."""
        return self.motor_thrust_at(self.battery_voltage * PWM_TOP / PWM_MAX)

    @property
    def max_thrust(self) -> float:
        """Return the total thrust of four motors at their ceiling (N)."""
        return 4.0 * self.max_thrust_per_motor

    @property
    def thrust_to_weight(self) -> float:
        """Return max thrust over weight (dimensionless); 2.7 for 29 g at 3.7 V (2.1+)."""
        return self.max_thrust / (self.mass * self.g)

    @property
    def max_tilt_deg(self) -> float:
        """Return the largest tilt (deg) at which full thrust still holds altitude: acos(1 / (T/W))."""
        tw = self.thrust_to_weight
        return math.degrees(math.acos(1.0 / tw)) if tw > 1.0 else 0.0

    # --- construction -------------------------------------------------------------------------
    def with_overrides(self, mapping: Mapping[str, object], where: str = "[vehicle]") -> CrazyflieParams:
        """Return a copy with the fields of ``mapping`` replaced; InputError naming ``where.key`` otherwise.

        The key ``model`` (one of ``VARIANTS``) first replaces the base by that variant;
        ``firmware`` (a tag of release.RELEASES) picks the firmware release; ``decks`` is
        checked (`decks.validate_decks`) and left to the CRTP face; the other keys then
        override it.
        """
        names = {f.name for f in dataclasses.fields(self)}
        base = self
        changes: dict[str, Any] = {}  # floats, and the firmware tag
        for key, value in mapping.items():
            if key == "model":
                base = variant(value, where=f"{where}.model")
                continue
            if key == "firmware":
                changes[key] = release(value, where=f"{where}.firmware").tag
                continue
            if key == "decks":  # not a parameter of the body: the CRTP face's (firmware_model.crazyflie.decks)
                validate_decks(value, f"{where}.decks")
                continue
            if key not in names:
                raise InputError(f"{where}.{key}: unknown vehicle parameter (have: model, {', '.join(sorted(names))})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InputError(f"{where}.{key}: must be a finite number, got {value!r}")
            changes[key] = float(value)
        try:
            return dataclasses.replace(base, **changes)
        except InputError as exc:
            raise InputError(str(exc).replace("[vehicle]", where, 1)) from None

    def to_array(self) -> np.ndarray:
        """Return the flat float64 parameter array the compiled kernel reads (layout ``P_*``)."""
        p = np.zeros(P_SIZE)
        p[P_MASS], p[P_G], p[P_ARM] = self.mass, self.g, self.arm_length
        p[P_IXX], p[P_IYY], p[P_IZZ] = self.ixx, self.iyy, self.izz
        p[P_GAMMA], p[P_KF] = self.thrust_to_torque, self.k_f
        p[P_FMAX], p[P_FMIN], p[P_TMAX] = self.max_thrust_per_motor, self.thrust_min, self.thrust_max
        p[P_TAU], p[P_TAU_DOWN] = self.motor_tau, self.motor_tau_down
        p[P_DRAG_XY], p[P_DRAG_Z] = self.drag_xy, self.drag_z
        p[P_V0], p[P_V1], p[P_V2], p[P_V3] = (self.vmotor2thrust0, self.vmotor2thrust1, self.vmotor2thrust2,
                                              self.vmotor2thrust3)
        p[P_VBAT] = self.battery_voltage
        p[P_GROUND] = self.ground_z
        v0, v1, v2, v3 = self.vmotor2thrust0, self.vmotor2thrust1, self.vmotor2thrust2, self.vmotor2thrust3
        pp = -v2 / (3.0 * v3)
        p[P_INV_P] = pp
        p[P_INV_Q0] = pp * pp * pp + (v2 * v1 - 3.0 * v3 * v0) / (6.0 * v3 * v3)
        p[P_INV_Q1] = 3.0 * v3 / (6.0 * v3 * v3)
        p[P_INV_RP] = v1 / (3.0 * v3) - pp * pp
        p[P_INV_RP3] = p[P_INV_RP] ** 3
        rel = release(self.firmware)
        p[P_BAT_FILTER] = rel.battery_filter
        p[P_BAT_QUADRATIC] = 1.0 if rel.battery_law is BatteryLaw.QUADRATIC_60G else 0.0
        return p


# The legacy 45 mm propellers (CONFIG_CRAZYFLIE_LEGACY_PROPELLERS, platform_defaults_cf2.h): the CF2.0 and
# the CF2.1 shipped with them; the 2.1+ propellers are the firmware's default build.
_LEGACY: dict[str, Any] = dict(vmotor2thrust0=-0.014830744918356092, vmotor2thrust1=0.04724465241828281,
               vmotor2thrust2=-0.01847364358025878, vmotor2thrust3=0.005960923942142)

VARIANTS: dict[str, CrazyflieParams] = {
    # Default: what a Crazyflie bought today runs with the firmware's default build (Kconfig default
    # CRAZYFLIE_21_PLUS), and the constants every firmware controller is built against (CF_MASS 29 g).
    "cf2.1+": CrazyflieParams(),
    # CF2.1 (brushed, legacy propellers): the legacy-propeller build; THRUST2TORQUE 0.007350862856566459 m.
    "cf2.1": CrazyflieParams(thrust_to_torque=0.007350862856566459, **_LEGACY),
    # CF2.0, the paper's vehicle: 27 g bare (the paper; Bitcraze CF2.0 datasheet), legacy propellers;
    # torque/thrust 0.005964552 m identified on a CF2.0 (Förster 2015), the firmware's constant until the
    # 2025 thrust rework. Its controllers still assume CF_MASS 29 g, as the firmware does.
    "cf2.0": CrazyflieParams(mass=0.027, thrust_to_torque=0.005964552, **_LEGACY),
}
DEFAULT_VARIANT = "cf2.1+"


def variant(name: object, where: str = "[vehicle].model") -> CrazyflieParams:
    """Return the parameters of vehicle variant ``name`` (a key of ``VARIANTS``); InputError naming ``where``."""
    if not isinstance(name, str) or name not in VARIANTS:
        raise InputError(f"{where}: unknown vehicle model {name!r} (have: {', '.join(VARIANTS)})")
    return VARIANTS[name]


def crazyflie2() -> CrazyflieParams:
    """Return the default Crazyflie parameters (the CF2.1+ build: CF_MASS 29 g, 2.1+ propellers, 3.7 V)."""
    return VARIANTS[DEFAULT_VARIANT]
