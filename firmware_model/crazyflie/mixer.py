"""The motor chain: a controller's output -> four PWM ratios -> the 8-bit duty the motors get -> thrust (N).

The firmware's order (stabilizer.c controlMotors): powerDistribution ->
batteryCompensation -> powerDistributionCap -> motorsSetRatio (motors.c).
- powerDistribution (power_distribution_quadrotor.c), into int32 counts (C truncation):
  legacy mode (controller_pid, controller_mellinger): r = roll/2, p = pitch/2 (int16),
  m1 = T - r + p + y, m2 = T - r - p - y, m3 = T + r - p + y, m4 = T + r + p - y
  ("pitch" is the legacy pitch, positive nose up); force/torque mode (controller_lee):
  per-rotor force from thrust (N) and torques (N m), arm = l/sqrt(2), THRUST2TORQUE,
  clipped at 0, ratio = f / THRUST_MAX * 65535.
- batteryCompensation: a low-passed supply voltage (0.01 per tick) and
  motorsCompensateBatteryVoltage: the ratio's thrust f = ratio/65535 THRUST_MAX is turned
  into the motor voltage that gives it (the inverse of the VMOTOR2THRUST cubic), as a
  ratio of the supply voltage; 0 below THRUST_MIN. A full battery thus needs a ratio
  below 65535 for THRUST_MAX, and the ratio may exceed 65535 when the command asks more.
- powerDistributionCap, *after* compensation: if the highest motor exceeds 65535, every
  motor is lowered by the excess (attitude differences survive, collective thrust gives
  way), then floored at the idle thrust (0). A motor thus gives up to the battery's
  ceiling (0.19 N at 3.7 V with 2.1+ propellers, 0.113 N at 3.0 V), not THRUST_MAX.
- motorsSetRatio: the timer gets ratio >> 8 (motors.h MOTORS_PWM_BITS 8).
Release 2023.02 (release.py; ``p[P_BAT_QUADRATIC]``) compensates with the older law: the
ratio read as grams of a 60 g scale, t = ratio / 65536 * 60, the voltage that gives them
-0.0006239 t^2 + 0.088 t, as a ratio of the unfiltered supply; no THRUST_MIN cut, and
below 2 V the ratio passes uncompensated.
The vehicle's motor then gives VMOTOR2THRUST(v_battery * ratio_8bit * 256 / 65535).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.params import (
    P_ARM,
    P_BAT_QUADRATIC,
    P_FMIN,
    P_GAMMA,
    P_INV_P,
    P_INV_Q0,
    P_INV_Q1,
    P_INV_RP,
    P_INV_RP3,
    P_TMAX,
    P_V0,
    P_V1,
    P_V2,
    P_V3,
    P_VBAT,
    PWM_BITS,
    PWM_MAX,
)

# Control output layout (the firmware's control_t), shared by every controller.
CTL_MODE, CTL_THRUST, CTL_ROLL, CTL_PITCH, CTL_YAW, CTL_THRUST_SI, CTL_TX, CTL_TY, CTL_TZ = range(9)
CTL_SIZE = 9
# The motor-chain array (``pwm`` in kernel.py): the four PWM ratios, then a memo of the inputs that
# produced the current thrust commands (control_t, filtered supply voltage, valid flag).
PWM_MEMO_CTL, PWM_MEMO_SUPPLY, PWM_MEMO_VALID, PWM_SIZE = 4, 4 + 9, 4 + 10, 4 + 11
MODE_LEGACY = 0.0  # controlModeLegacy
MODE_FORCE_TORQUE = 1.0  # controlModeForceTorque

_SQRT1_2 = 0.7071067811865476


@cached_kernel
def f32(v):
    """Return ``v`` rounded to the nearest float32, as the firmware stores a float before it truncates it to an int.

    Without it a float64 40525.9988 truncates to 40525 where the firmware's float32 40526.0 gives 40526, and
    one count at an 8-bit boundary changes the flight (docs/fidelity.md).
    """
    return np.float64(np.float32(v))


@cached_kernel
def saturate_int16(v):
    """Return ``v`` as the firmware stores it in an int16_t: truncated toward zero, clamped to +-32767.

    Used by the mixer (r, p, control_t.yaw) and by pid.py (attitude_pid_controller.c
    saturateSignedInt16).
    """
    if v > 32767.0:
        return 32767.0
    if v < -32767.0:
        return -32767.0
    return float(int(v))


@cached_kernel
def to_int32(v):
    """Return ``v`` as C stores a float in an int32_t: truncated toward zero (clamped to the int32 range)."""
    if v >= 2147483647.0:
        return 2147483647.0
    if v <= -2147483648.0:
        return -2147483648.0
    return float(int(v))


@cached_kernel
def distribute(ctl, p, pwm):
    """Fill ``pwm`` (4, uncapped int32 counts) from the control output ``ctl`` (layout ``CTL_*``)."""
    if ctl[CTL_MODE] == MODE_FORCE_TORQUE:
        arm = _SQRT1_2 * p[P_ARM]
        roll_part = 0.25 / arm * ctl[CTL_TX]
        pitch_part = 0.25 / arm * ctl[CTL_TY]
        thrust_part = 0.25 * ctl[CTL_THRUST_SI]
        yaw_part = 0.25 * ctl[CTL_TZ] / p[P_GAMMA]
        pwm[0] = thrust_part - roll_part - pitch_part - yaw_part
        pwm[1] = thrust_part - roll_part + pitch_part + yaw_part
        pwm[2] = thrust_part + roll_part + pitch_part - yaw_part
        pwm[3] = thrust_part + roll_part - pitch_part + yaw_part
        for i in range(4):
            f = pwm[i] if pwm[i] > 0.0 else 0.0
            pwm[i] = to_int32(f / p[P_TMAX] * PWM_MAX)
    else:
        t = ctl[CTL_THRUST]
        r = saturate_int16(ctl[CTL_ROLL] / 2.0)
        q = saturate_int16(ctl[CTL_PITCH] / 2.0)
        y = saturate_int16(ctl[CTL_YAW])  # control_t.yaw is an int16_t
        pwm[0] = to_int32(f32(t - r + q + y))  # float32 sums (control_t.thrust is a float)
        pwm[1] = to_int32(f32(t - r - q - y))
        pwm[2] = to_int32(f32(t + r - q + y))
        pwm[3] = to_int32(f32(t + r + q - y))


@cached_kernel
def compensate_one(ratio, inv_supply, p):
    """Return motorsCompensateBatteryVoltage (motors.c): the ratio giving ``ratio``'s thrust at 1/``inv_supply`` V.

    The firmware's Cardano inversion of the VMOTOR2THRUST cubic, with its constant parts
    computed once (params.to_array P_INV_*) and cbrtf(q + qrp) + cbrtf(q - qrp) taken as
    c - (r - p^2) / c, c = cbrt(q + qrp) (the two roots' product is -(r - p^2)): the same
    number to rounding, at a third of the cost in the 1 kHz loop.
    """
    thrust = ratio * (1.0 / PWM_MAX) * p[P_TMAX]
    if thrust < p[P_FMIN]:
        return 0.0
    q = p[P_INV_Q0] + p[P_INV_Q1] * thrust
    qrp = math.sqrt(q * q + p[P_INV_RP3])
    c = np.cbrt(q + qrp)
    volts = (c - p[P_INV_RP] / c if c != 0.0 else np.cbrt(q - qrp)) + p[P_INV_P]
    return PWM_MAX * volts * inv_supply


# motors.c:195-196 of 2023.02: thrust (g) on a 60 g full scale, motor volts = Q2 t^2 + Q1 t.
_Q_SCALE_G, _Q2, _Q1 = 60.0, -0.0006239, 0.088
_Q2_32, _Q1_32 = float(np.float32(_Q2)), float(np.float32(_Q1))  # the float literals -0.0006239f, 0.088f


@cached_kernel
def compensate(pwm, supply, p):
    """Battery-compensate the four uncapped counts ``pwm`` in place (stabilizer.c batteryCompensation)."""
    if p[P_BAT_QUADRATIC] != 0.0:
        if supply < 2.0:  # 2023.02: a damaged battery leaves the ratios uncompensated
            return
        s32 = f32(supply)
        for i in range(4):  # each step in float32, as motors.c computes it
            t = f32(f32(pwm[i] / 65536.0) * _Q_SCALE_G)
            volts = f32(f32(f32(f32(_Q2_32 * t) * t)) + f32(_Q1_32 * t))
            pwm[i] = to_int32(f32(PWM_MAX * f32(volts / s32)))
        return
    if supply < 2.0:  # a damaged battery: motorsCompensateBatteryVoltage returns 0
        for i in range(4):
            pwm[i] = 0.0
        return
    inv = 1.0 / supply
    for i in range(4):
        pwm[i] = to_int32(compensate_one(pwm[i], inv, p))


@cached_kernel
def cap(pwm):
    """Return True if ``pwm`` was capped; caps it in place as powerDistributionCap (after compensation).

    All motors are lowered by the top motor's excess over 65535, then floored at 0 (idle).
    """
    top = 0.0
    for i in range(4):
        if pwm[i] > top:
            top = pwm[i]
    reduction = top - PWM_MAX if top > PWM_MAX else 0.0
    for i in range(4):
        v = pwm[i] - reduction
        pwm[i] = v if v > 0.0 else 0.0
    return reduction > 0.0


@cached_kernel
def motor_chain(ctl, supply, p, pwm, f_cmd):
    """Run the chain (distribute, compensate, cap, 8-bit PWM, motor) from ``ctl`` into ``f_cmd``, memoised.

    The controllers update control_t at 500 Hz and the supply filter settles, so at 1 kHz
    every other tick repeats the last inputs: then the last thrust commands stand (the
    same numbers; the chain is a pure function of control_t and the supply voltage).
    """
    if pwm[PWM_MEMO_VALID] != 0.0 and pwm[PWM_MEMO_SUPPLY] == supply:
        same = True
        for i in range(CTL_SIZE):
            if pwm[PWM_MEMO_CTL + i] != ctl[i]:
                same = False
                break
        if same:
            return
    distribute(ctl, p, pwm)
    compensate(pwm, supply, p)
    cap(pwm)
    pwm_to_thrust(pwm, p, f_cmd)
    for i in range(CTL_SIZE):
        pwm[PWM_MEMO_CTL + i] = ctl[i]
    pwm[PWM_MEMO_SUPPLY] = supply
    pwm[PWM_MEMO_VALID] = 1.0


@cached_kernel
def motor_thrust(volts, p):
    """Return one motor's thrust (N) at ``volts`` on its terminals: the VMOTOR2THRUST cubic, floored at 0."""
    f = p[P_V0] + volts * (p[P_V1] + volts * (p[P_V2] + volts * p[P_V3]))
    return f if f > 0.0 else 0.0


@cached_kernel
def pwm_to_thrust(pwm, p, f_cmd):
    """Fill ``f_cmd`` (4, N) with the thrust each motor gives at the 8-bit duty of ``pwm`` (4, capped ratios)."""
    shift = 16 - PWM_BITS
    for i in range(4):
        duty = float((int(pwm[i]) >> shift) << shift)  # motorsConv16ToBits, back on the 16-bit scale
        f_cmd[i] = motor_thrust(p[P_VBAT] * duty / PWM_MAX, p)
