"""controller_lee of crazyflie-firmware: Lee's geometric tracking controller on SE(3), compiled.

Facts from src/modules/src/controller/controller_lee.c (re-written, not copied):
500 Hz; F_d = a_ff + g z + Kpos_D e_v + Kpos_P e_p + Kpos_I int(e_p) (an
acceleration; errors clamped to +-100); thrust = m F_d . z_body (N), integrators
reset below 0.01 N; z_des = F_d / |F_d|, y_des = z_des x x_c(yaw), x_des = y_des x z_des;
e_R = 1/2 vee(R_des^T R - R^T R_des); w_r = R^T R_des w_des with w_des = 0 for
position setpoints (no jerk, no yaw rate); torque
u = -KR e_R - Komega (w - w_r) - KI int(e_R) + w x J w, sent in force/torque
mode to the mixer. Full-state feedforward (velocity, acceleration).
Watchdog level-out: the firmware's Lee still takes its position branch because
mode.z stays absolute, so it holds the last setpoint's position (yaw held).
"""

from __future__ import annotations

import math
import sys

from firmware_model.crazyflie import kernel
from firmware_model.crazyflie.commander import MODE_LEVEL, MODE_STOP, SP_AX, SP_MODE, SP_VX, SP_X, SP_YAW
from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.estimate import E_PX, E_QW, E_QX, E_QY, E_QZ, E_VX, E_WX, E_WY, E_WZ
from firmware_model.crazyflie.gains import FirmwareParam, Gain
from firmware_model.crazyflie.mixer import CTL_MODE, CTL_THRUST_SI, CTL_TX, CTL_TY, CTL_TZ, MODE_FORCE_TORQUE
from firmware_model.crazyflie.rotation import quat_to_rotation

NAME = "lee"
USES_FEEDFORWARD = True
_SRC = "controller_lee.c g_self"

GAINS: tuple[Gain, ...] = (
    Gain("CF_LEE_MASS", 0.029, "kg", f"{_SRC} .mass = CF_MASS (platform_defaults_cf2.h; not [vehicle] mass)"),
    Gain("CF_LEE_KP_XY", 7.0, "1/s^2", f"{_SRC} .Kpos_P"),
    Gain("CF_LEE_KP_Z", 7.0, "1/s^2", f"{_SRC} .Kpos_P"),
    Gain("CF_LEE_KD_XY", 4.0, "1/s", f"{_SRC} .Kpos_D"),
    Gain("CF_LEE_KD_Z", 4.0, "1/s", f"{_SRC} .Kpos_D"),
    Gain("CF_LEE_KI_XY", 0.0, "1/s^3", f"{_SRC} .Kpos_I"),
    Gain("CF_LEE_KI_Z", 0.0, "1/s^3", f"{_SRC} .Kpos_I"),
    Gain("CF_LEE_EP_LIM", 100.0, "m", f"{_SRC} .Kpos_P_limit"),
    Gain("CF_LEE_EV_LIM", 100.0, "m/s", f"{_SRC} .Kpos_D_limit"),
    Gain("CF_LEE_KR_XY", 0.007, "N m", f"{_SRC} .KR"),
    Gain("CF_LEE_KR_Z", 0.008, "N m", f"{_SRC} .KR"),
    Gain("CF_LEE_KW_XY", 0.00115, "N m s", f"{_SRC} .Komega"),
    Gain("CF_LEE_KW_Z", 0.002, "N m s", f"{_SRC} .Komega"),
    Gain("CF_LEE_KI_R_XY", 0.03, "N m/s", f"{_SRC} .KI"),
    Gain("CF_LEE_KI_R_Z", 0.03, "N m/s", f"{_SRC} .KI"),
    Gain("CF_LEE_JXX", 16.571710e-6, "kg m^2", f"{_SRC} .J (Förster 2015)"),
    Gain("CF_LEE_JYY", 16.655602e-6, "kg m^2", f"{_SRC} .J (Förster 2015)"),
    Gain("CF_LEE_JZZ", 29.261652e-6, "kg m^2", f"{_SRC} .J (Förster 2015)"),
)
# The firmware's parameters for these gains, in its TOC order (controller_lee.c group ctrlLee at
# crazyflie-firmware 2a18fc299d7b, plain PARAM_ADD: not persistent); x and y share the model's xy gain.
FIRMWARE: tuple[FirmwareParam, ...] = tuple(
    FirmwareParam(f"ctrlLee.{name}", f"CF_LEE_{gain}", persistent=False)
    for name, gain in (("KR_x", "KR_XY"), ("KR_y", "KR_XY"), ("KR_z", "KR_Z"),
                       ("KI_x", "KI_R_XY"), ("KI_y", "KI_R_XY"), ("KI_z", "KI_R_Z"),
                       ("Kw_x", "KW_XY"), ("Kw_y", "KW_XY"), ("Kw_z", "KW_Z"),
                       ("J_x", "JXX"), ("J_y", "JYY"), ("J_z", "JZZ"),
                       ("Kpos_Px", "KP_XY"), ("Kpos_Py", "KP_XY"), ("Kpos_Pz", "KP_Z"), ("Kpos_P_limit", "EP_LIM"),
                       ("Kpos_Dx", "KD_XY"), ("Kpos_Dy", "KD_XY"), ("Kpos_Dz", "KD_Z"), ("Kpos_D_limit", "EV_LIM"),
                       ("Kpos_Ix", "KI_XY"), ("Kpos_Iy", "KI_XY"), ("Kpos_Iz", "KI_Z"), ("mass", "MASS")))
(G_MASS, G_KP_XY, G_KP_Z, G_KD_XY, G_KD_Z, G_KI_XY, G_KI_Z, G_EP_LIM, G_EV_LIM, G_KR_XY, G_KR_Z, G_KW_XY,
 G_KW_Z, G_KI_XY_R, G_KI_Z_R, G_JXX, G_JYY, G_JZZ) = range(18)

S_IPX, S_IPY, S_IPZ, S_IAX, S_IAY, S_IAZ = range(6)
STATE_SIZE = 6
DT = 0.002  # s, ATTITUDE_RATE 500 Hz
GRAVITY = 9.81  # m/s^2, GRAVITY_MAGNITUDE


@cached_kernel
def reset(g, s, est):
    """Zero the position and attitude integrators (controllerLeeReset)."""
    for i in range(STATE_SIZE):
        s[i] = 0.0


@cached_kernel
def _clamp(v, lim):
    return min(max(v, -lim), lim)


@cached_kernel
def control(tick, sp, est, g, s, ctl):
    """Run controller_lee at physics tick ``tick`` (acts every 2nd tick, 500 Hz); write ``ctl``."""
    ctl[CTL_MODE] = MODE_FORCE_TORQUE
    if tick % 2 != 0:
        return
    if sp[SP_MODE] == MODE_STOP:
        ctl[CTL_THRUST_SI] = 0.0
        ctl[CTL_TX] = 0.0
        ctl[CTL_TY] = 0.0
        ctl[CTL_TZ] = 0.0
        reset(g, s, est)
        return
    qw, qx, qy, qz = est[E_QW], est[E_QX], est[E_QY], est[E_QZ]
    if sp[SP_MODE] == MODE_LEVEL:
        yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))  # yaw rate 0
    else:
        yaw = sp[SP_YAW]
    elim, vlim = g[G_EP_LIM], g[G_EV_LIM]
    epx = _clamp(sp[SP_X] - est[E_PX], elim)
    epy = _clamp(sp[SP_X + 1] - est[E_PX + 1], elim)
    epz = _clamp(sp[SP_X + 2] - est[E_PX + 2], elim)
    evx = _clamp(sp[SP_VX] - est[E_VX], vlim)
    evy = _clamp(sp[SP_VX + 1] - est[E_VX + 1], vlim)
    evz = _clamp(sp[SP_VX + 2] - est[E_VX + 2], vlim)
    s[S_IPX] += DT * epx
    s[S_IPY] += DT * epy
    s[S_IPZ] += DT * epz
    fx = sp[SP_AX] + g[G_KD_XY] * evx + g[G_KP_XY] * epx + g[G_KI_XY] * s[S_IPX]
    fy = sp[SP_AX + 1] + g[G_KD_XY] * evy + g[G_KP_XY] * epy + g[G_KI_XY] * s[S_IPY]
    fz = sp[SP_AX + 2] + GRAVITY + g[G_KD_Z] * evz + g[G_KP_Z] * epz + g[G_KI_Z] * s[S_IPZ]

    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotation(qw, qx, qy, qz)
    thrust = g[G_MASS] * (fx * r02 + fy * r12 + fz * r22)
    if thrust < 0.01:
        reset(g, s, est)  # "reset the accumulated error while on the ground"
    zdx, zdy, zdz = 0.0, 0.0, 1.0
    if thrust > 0.0:
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        zdx, zdy, zdz = fx / fn, fy / fn, fz / fn
    xcx, xcy = math.cos(yaw), math.sin(yaw)
    ydx = -zdz * xcy
    ydy = zdz * xcx
    ydz = zdx * xcy - zdy * xcx
    yn = math.sqrt(ydx * ydx + ydy * ydy + ydz * ydz)
    if yn > 0.0:
        ydx, ydy, ydz = ydx / yn, ydy / yn, ydz / yn
    else:
        ydx, ydy, ydz = 0.0, 1.0, 0.0
    xdx = ydy * zdz - ydz * zdy
    xdy = ydz * zdx - ydx * zdz
    xdz = ydx * zdy - ydy * zdx
    erx = 0.5 * ((zdx * r01 + zdy * r11 + zdz * r21) - (ydx * r02 + ydy * r12 + ydz * r22))
    ery = 0.5 * ((xdx * r02 + xdy * r12 + xdz * r22) - (zdx * r00 + zdy * r10 + zdz * r20))
    erz = 0.5 * ((ydx * r00 + ydy * r10 + ydz * r20) - (xdx * r01 + xdy * r11 + xdz * r21))
    wx, wy, wz = est[E_WX], est[E_WY], est[E_WZ]
    s[S_IAX] += DT * erx
    s[S_IAY] += DT * ery
    s[S_IAZ] += DT * erz
    jx, jy, jz = g[G_JXX], g[G_JYY], g[G_JZZ]
    ctl[CTL_THRUST_SI] = thrust
    ctl[CTL_TX] = -g[G_KR_XY] * erx - g[G_KW_XY] * wx - g[G_KI_XY_R] * s[S_IAX] + (wy * jz * wz - wz * jy * wy)
    ctl[CTL_TY] = -g[G_KR_XY] * ery - g[G_KW_XY] * wy - g[G_KI_XY_R] * s[S_IAY] + (wz * jx * wx - wx * jz * wz)
    ctl[CTL_TZ] = -g[G_KR_Z] * erz - g[G_KW_Z] * wz - g[G_KI_Z_R] * s[S_IAZ] + (wx * jy * wy - wy * jx * wx)


# The compiled loop bound to this controller (kernel.bind; kernel.py says why it is per module).
run_ticks, run_track = kernel.bind(sys.modules[__name__])
