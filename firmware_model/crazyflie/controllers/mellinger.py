"""controller_mellinger of crazyflie-firmware: the paper's nonlinear geometric controller, compiled.

Facts from src/modules/src/controller/controller_mellinger.c (re-written, not
copied): 500 Hz; desired force F = m (a_ff + g z) + kp e_p + kd e_v + ki int(e_p)
(integral clamped to i_range); collective thrust = F . z_body (no normalisation),
output in PWM as massThrust * thrust; z_des = F / |F|, y_des = z_des x x_c(yaw)
normalised, x_des = y_des x z_des; attitude error e_R = vee(R_des^T R - R^T R_des)
(no factor 1/2, as the firmware's "fast version"); moments
M = -kR e_R + kw (w_des - w) + ki_m int(-e_R) + kd_omega_rp d/dt(w_des - w)
(roll/pitch), clamped to +-32000 and sent to the legacy mixer. Full-state
feedforward: the setpoint's velocity and acceleration are used.
Watchdog level-out (x/y disabled, roll/pitch abs, z abs) takes the firmware's
"unknown combination of modes" branch: hover on the setpoint z, yaw held.
Computed in a right-handed body frame; the legacy pitch sign is applied once,
at the output (the firmware flips e_R.y and w.y instead: the same numbers).
"""

from __future__ import annotations

import math
import sys

from firmware_model.crazyflie import kernel
from firmware_model.crazyflie.commander import MODE_LEVEL, MODE_STOP, SP_AX, SP_MODE, SP_VX, SP_X, SP_YAW
from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.estimate import E_PX, E_QW, E_QX, E_QY, E_QZ, E_VX, E_WX, E_WY, E_WZ
from firmware_model.crazyflie.gains import FirmwareParam, Gain
from firmware_model.crazyflie.mixer import CTL_MODE, CTL_PITCH, CTL_ROLL, CTL_THRUST, CTL_YAW, MODE_LEGACY
from firmware_model.crazyflie.rotation import quat_to_rotation

NAME = "mellinger"
USES_FEEDFORWARD = True
_SRC = "controller_mellinger.c g_self"

GAINS: tuple[Gain, ...] = (
    Gain("CF_MEL_MASS", 0.029, "kg", f"{_SRC} .mass = CF_MASS (platform_defaults_cf2.h; not [vehicle] mass)"),
    Gain("CF_MEL_MTHRUST", 132000.0, "PWM/N", f"{_SRC} .massThrust"),
    Gain("CF_MEL_KP_XY", 0.4, "N/m", f"{_SRC} .kp_xy"),
    Gain("CF_MEL_KD_XY", 0.2, "N s/m", f"{_SRC} .kd_xy"),
    Gain("CF_MEL_KI_XY", 0.05, "N/(m s)", f"{_SRC} .ki_xy"),
    Gain("CF_MEL_IR_XY", 2.0, "m s", f"{_SRC} .i_range_xy"),
    Gain("CF_MEL_KP_Z", 1.25, "N/m", f"{_SRC} .kp_z"),
    Gain("CF_MEL_KD_Z", 0.4, "N s/m", f"{_SRC} .kd_z"),
    Gain("CF_MEL_KI_Z", 0.05, "N/(m s)", f"{_SRC} .ki_z"),
    Gain("CF_MEL_IR_Z", 0.4, "m s", f"{_SRC} .i_range_z"),
    Gain("CF_MEL_KR_XY", 70000.0, "PWM", f"{_SRC} .kR_xy"),
    Gain("CF_MEL_KW_XY", 20000.0, "PWM s", f"{_SRC} .kw_xy"),
    Gain("CF_MEL_KI_M_XY", 0.0, "PWM/s", f"{_SRC} .ki_m_xy"),
    Gain("CF_MEL_IR_M_XY", 1.0, "s", f"{_SRC} .i_range_m_xy"),
    Gain("CF_MEL_KR_Z", 60000.0, "PWM", f"{_SRC} .kR_z"),
    Gain("CF_MEL_KW_Z", 12000.0, "PWM s", f"{_SRC} .kw_z"),
    Gain("CF_MEL_KI_M_Z", 500.0, "PWM/s", f"{_SRC} .ki_m_z"),
    Gain("CF_MEL_IR_M_Z", 1500.0, "s", f"{_SRC} .i_range_m_z"),
    Gain("CF_MEL_KD_OM_RP", 200.0, "PWM s^2", f"{_SRC} .kd_omega_rp"),
)
# The firmware's parameters for these gains, in its TOC order (controller_mellinger.c group ctrlMel at
# crazyflie-firmware 2a18fc299d7b); all but the integration ranges are PARAM_CORE.
FIRMWARE: tuple[FirmwareParam, ...] = tuple(
    FirmwareParam(f"ctrlMel.{name}", f"CF_MEL_{gain}", core=not name.startswith("i_range"))
    for name, gain in (("kp_xy", "KP_XY"), ("kd_xy", "KD_XY"), ("ki_xy", "KI_XY"), ("i_range_xy", "IR_XY"),
                       ("kp_z", "KP_Z"), ("kd_z", "KD_Z"), ("ki_z", "KI_Z"), ("i_range_z", "IR_Z"),
                       ("mass", "MASS"), ("massThrust", "MTHRUST"), ("kR_xy", "KR_XY"), ("kR_z", "KR_Z"),
                       ("kw_xy", "KW_XY"), ("kw_z", "KW_Z"), ("ki_m_xy", "KI_M_XY"), ("ki_m_z", "KI_M_Z"),
                       ("kd_omega_rp", "KD_OM_RP"), ("i_range_m_xy", "IR_M_XY"), ("i_range_m_z", "IR_M_Z")))
(G_MASS, G_MTHRUST, G_KP_XY, G_KD_XY, G_KI_XY, G_IR_XY, G_KP_Z, G_KD_Z, G_KI_Z, G_IR_Z, G_KR_XY, G_KW_XY,
 G_KI_M_XY, G_IR_M_XY, G_KR_Z, G_KW_Z, G_KI_M_Z, G_IR_M_Z, G_KD_OM) = range(19)

S_IX, S_IY, S_IZ, S_IMX, S_IMY, S_IMZ, S_PREV_WX, S_PREV_WY = range(8)
STATE_SIZE = 8
DT = 0.002  # s, ATTITUDE_RATE 500 Hz
GRAVITY = 9.81  # m/s^2, GRAVITY_MAGNITUDE


@cached_kernel
def reset(g, s, est):
    """controllerMellingerInit: zero the integrators and the rate memory (prev_omega starts at 0, as g_self)."""
    for i in range(STATE_SIZE):
        s[i] = 0.0


@cached_kernel
def _reset_integrators(s):
    # controllerMellingerReset: the integrators only; prev_omega_* keeps its value.
    for i in (S_IX, S_IY, S_IZ, S_IMX, S_IMY, S_IMZ):
        s[i] = 0.0


@cached_kernel
def _clamp(v, lo, hi):
    return min(max(v, lo), hi)


@cached_kernel
def _target_force(sp, est, g, s, mode):
    # F_des (N) and the desired yaw (rad); updates the position integrators.
    ex = sp[SP_X] - est[E_PX]
    ey = sp[SP_X + 1] - est[E_PX + 1]
    ez = sp[SP_X + 2] - est[E_PX + 2]
    evx = sp[SP_VX] - est[E_VX]
    evy = sp[SP_VX + 1] - est[E_VX + 1]
    evz = sp[SP_VX + 2] - est[E_VX + 2]
    s[S_IZ] = _clamp(s[S_IZ] + ez * DT, -g[G_IR_Z], g[G_IR_Z])
    s[S_IX] = _clamp(s[S_IX] + ex * DT, -g[G_IR_XY], g[G_IR_XY])
    s[S_IY] = _clamp(s[S_IY] + ey * DT, -g[G_IR_XY], g[G_IR_XY])
    m = g[G_MASS]
    if mode == MODE_LEVEL:
        # "Unknown combination of modes": hover on the z setpoint, the kept velocity feedforward
        # in e_v, but no acceleration feedforward; yaw held.
        qw, qx, qy, qz = est[E_QW], est[E_QX], est[E_QY], est[E_QZ]
        fz = m * GRAVITY + g[G_KP_Z] * ez + g[G_KD_Z] * evz + g[G_KI_Z] * s[S_IZ]
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return 0.0, 0.0, fz, yaw
    fz = m * (sp[SP_AX + 2] + GRAVITY) + g[G_KP_Z] * ez + g[G_KD_Z] * evz + g[G_KI_Z] * s[S_IZ]
    fx = m * sp[SP_AX] + g[G_KP_XY] * ex + g[G_KD_XY] * evx + g[G_KI_XY] * s[S_IX]
    fy = m * sp[SP_AX + 1] + g[G_KP_XY] * ey + g[G_KD_XY] * evy + g[G_KI_XY] * s[S_IY]
    return fx, fy, fz, sp[SP_YAW]


@cached_kernel
def control(tick, sp, est, g, s, ctl):
    """Run controller_mellinger at physics tick ``tick`` (acts every 2nd tick, 500 Hz); write ``ctl``."""
    ctl[CTL_MODE] = MODE_LEGACY
    if tick % 2 != 0:
        return
    mode = sp[SP_MODE]
    if mode == MODE_STOP:
        # The null setpoint is an "unknown combination of modes" with thrust 0: the firmware still runs
        # the whole law, so its rate memory follows the gyro (the next update's D term differences from
        # it), then the zero thrust zeroes the output and controllerMellingerReset the integrators.
        s[S_PREV_WX] = est[E_WX]
        s[S_PREV_WY] = est[E_WY]
        ctl[CTL_THRUST] = 0.0
        ctl[CTL_ROLL] = 0.0
        ctl[CTL_PITCH] = 0.0
        ctl[CTL_YAW] = 0.0
        _reset_integrators(s)
        return
    fx, fy, fz, yaw = _target_force(sp, est, g, s, mode)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotation(est[E_QW], est[E_QX], est[E_QY], est[E_QZ])
    thrust = fx * r02 + fy * r12 + fz * r22  # F . z_body
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    if fn > 0.0:
        zdx, zdy, zdz = fx / fn, fy / fn, fz / fn
    else:
        zdx, zdy, zdz = 0.0, 0.0, 1.0
    xcx, xcy = math.cos(yaw), math.sin(yaw)
    # y_des = z_des x x_c, normalised; x_des = y_des x z_des
    ydx = -zdz * xcy
    ydy = zdz * xcx
    ydz = zdx * xcy - zdy * xcx
    yn = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    if yn > 0.0:
        ydx, ydy, ydz = ydx / yn, ydy / yn, ydz / yn
    else:  # z_des along x_c (a 90 degree tilt): the firmware would divide by zero; keep y level
        ydx, ydy, ydz = -xcy, xcx, 0.0
    xdx = ydy * zdz - ydz * zdy
    xdy = ydz * zdx - ydx * zdz
    xdz = ydx * zdy - ydy * zdx
    # e_R = vee(R_d^T R - R^T R_d), A_ij = d_i . r_j
    erx = (zdx * r01 + zdy * r11 + zdz * r21) - (ydx * r02 + ydy * r12 + ydz * r22)
    ery = (xdx * r02 + xdy * r12 + xdz * r22) - (zdx * r00 + zdy * r10 + zdz * r20)
    erz = (ydx * r00 + ydy * r10 + ydz * r20) - (xdx * r01 + xdy * r11 + xdz * r21)

    wx, wy, wz = est[E_WX], est[E_WY], est[E_WZ]
    # Setpoint body rates are zero for position setpoints, so e_w = -w.
    dwx = -(wx - s[S_PREV_WX]) / DT
    dwy = -(wy - s[S_PREV_WY]) / DT
    s[S_PREV_WX] = wx
    s[S_PREV_WY] = wy
    s[S_IMX] = _clamp(s[S_IMX] - erx * DT, -g[G_IR_M_XY], g[G_IR_M_XY])
    s[S_IMY] = _clamp(s[S_IMY] - ery * DT, -g[G_IR_M_XY], g[G_IR_M_XY])
    s[S_IMZ] = _clamp(s[S_IMZ] - erz * DT, -g[G_IR_M_Z], g[G_IR_M_Z])
    mx = -g[G_KR_XY] * erx - g[G_KW_XY] * wx + g[G_KI_M_XY] * s[S_IMX] + g[G_KD_OM] * dwx
    my = -g[G_KR_XY] * ery - g[G_KW_XY] * wy + g[G_KI_M_XY] * s[S_IMY] + g[G_KD_OM] * dwy
    mz = -g[G_KR_Z] * erz - g[G_KW_Z] * wz + g[G_KI_M_Z] * s[S_IMZ]

    ctl[CTL_THRUST] = g[G_MTHRUST] * thrust
    if ctl[CTL_THRUST] > 0.0:
        # control_t.roll/pitch/yaw are int16_t: the clamped moments are truncated toward zero.
        ctl[CTL_ROLL] = float(int(_clamp(mx, -32000.0, 32000.0)))
        ctl[CTL_PITCH] = float(int(_clamp(-my, -32000.0, 32000.0)))  # legacy pitch: nose up positive
        ctl[CTL_YAW] = float(int(_clamp(-mz, -32000.0, 32000.0)))
    else:
        ctl[CTL_ROLL] = 0.0
        ctl[CTL_PITCH] = 0.0
        ctl[CTL_YAW] = 0.0
        _reset_integrators(s)


# The compiled loop bound to this controller (kernel.bind; kernel.py says why it is per module).
run_ticks, run_track = kernel.bind(sys.modules[__name__])
