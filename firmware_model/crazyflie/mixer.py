"""Power distribution: a controller's output -> four motor PWM commands -> four thrust commands (N).

Facts from crazyflie-firmware src/modules/src/power_distribution_quadrotor.c:
- legacy mode (controller_pid, controller_mellinger): thrust and the roll/pitch/yaw
  commands are PWM counts (int16); r = roll/2, p = pitch/2 (truncated to int16),
  m1 = T - r + p + y, m2 = T - r - p - y, m3 = T + r - p + y, m4 = T + r + p - y.
  "pitch" is the firmware's legacy pitch (positive nose up, the opposite of a
  right-handed rotation about body y).
- force/torque mode (controller_lee): per-rotor force from thrust (N) and
  torques (N m) with arm = l/sqrt(2) and THRUST2TORQUE, clipped at 0, then
  PWM = f / THRUST_MAX * 65535.
- capping (powerDistributionCap): if the highest motor exceeds 65535, *every*
  motor is lowered by the excess, so the attitude differences survive and the
  collective thrust gives way; then each is floored at the idle thrust (0).
Motor map (motors.c, battery compensated): thrust = c0 + c1 pwm + c2 pwm^2,
0 below THRUST_MIN, capped at THRUST_MAX.
"""

from __future__ import annotations

from numba import njit

from firmware_model.crazyflie.params import P_ARM, P_C0, P_C1, P_C2, P_FMAX, P_FMIN, P_GAMMA, PWM_MAX

# Control output layout (the firmware's control_t), shared by every controller.
CTL_MODE, CTL_THRUST, CTL_ROLL, CTL_PITCH, CTL_YAW, CTL_THRUST_SI, CTL_TX, CTL_TY, CTL_TZ = range(9)
CTL_SIZE = 9
MODE_LEGACY = 0.0  # controlModeLegacy
MODE_FORCE_TORQUE = 1.0  # controlModeForceTorque

_SQRT1_2 = 0.7071067811865476


@njit(cache=True)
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


@njit(cache=True)
def distribute(ctl, p, pwm):
    """Fill ``pwm`` (4, uncapped counts) from the control output ``ctl`` (layout ``CTL_*``)."""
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
            pwm[i] = f / p[P_FMAX] * PWM_MAX
    else:
        t = ctl[CTL_THRUST]
        r = saturate_int16(ctl[CTL_ROLL] / 2.0)
        q = saturate_int16(ctl[CTL_PITCH] / 2.0)
        y = saturate_int16(ctl[CTL_YAW])  # control_t.yaw is an int16_t
        pwm[0] = t - r + q + y
        pwm[1] = t - r - q - y
        pwm[2] = t + r - q + y
        pwm[3] = t + r + q - y


@njit(cache=True)
def cap(pwm):
    """Return True if ``pwm`` was capped; caps it in place as powerDistributionCap.

    All motors are lowered by the top motor's excess over 65535, then floored at 0 (idle).
    """
    top = pwm[0]
    for i in range(1, 4):
        if pwm[i] > top:
            top = pwm[i]
    reduction = top - PWM_MAX if top > PWM_MAX else 0.0
    for i in range(4):
        v = float(int(pwm[i] - reduction))
        pwm[i] = v if v > 0.0 else 0.0
    return reduction > 0.0


@njit(cache=True)
def pwm_to_thrust(pwm, p, f_cmd):
    """Fill ``f_cmd`` (4, N) with the thrust each motor is commanded to by ``pwm`` (4, capped counts)."""
    for i in range(4):
        u = pwm[i]
        if u <= 0.0:
            f_cmd[i] = 0.0
            continue
        f = p[P_C0] + p[P_C1] * u + p[P_C2] * u * u
        if f < p[P_FMIN]:
            f = 0.0
        if f > p[P_FMAX]:
            f = p[P_FMAX]
        f_cmd[i] = f
