"""Rigid-body dynamics of the quadrotor at 1 kHz: the paper's eqs. (1)-(3), compiled scalar code.

State (flat float64 array, layout ``X_*``): position and velocity in the z-up lab
frame, attitude quaternion (w, x, y, z) body->lab, body angular rate, the four
rotor speeds, and a landed flag.

Rotor forces F_i = k_f w_i^2 and drag moments M_i = gamma F_i (paper eq. 1, 3).
The paper's eq. (3) is written for a "+" layout; the Crazyflie is an "X": rotor
i sits at (+-d, +-d) with d = l / sqrt(2), M1 front-right (+d, -d), M2
back-right (-d, -d), M3 back-left (-d, +d), M4 front-left (+d, +d); M1 and M3
spin the same way. Signs follow crazyflie-firmware power_distribution_quadrotor.c
(powerDistributionForceTorque): torque_x = d(-F1 - F2 + F3 + F4),
torque_y = d(-F1 + F2 + F3 - F4), torque_z = gamma(-F1 + F2 - F3 + F4).

Integration: translation exact for the step's constant acceleration (so free fall
is z0 - g t^2 / 2 to rounding), Euler's rotation equation explicit, quaternion
by the exact exponential of the new rate, rotor speeds by the exact first-order
lag toward the commanded speed (spin-up and spin-down time constants). Ground: the floor at ``ground_z`` carries the
vehicle; touching it stops it (inelastic, no bounce, no tipping).
"""

from __future__ import annotations

import math

from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.params import (
    P_ALPHA_DOWN,
    P_ALPHA_DT,
    P_ALPHA_UP,
    P_ARM,
    P_DRAG_XY,
    P_DRAG_Z,
    P_FMAX,
    P_G,
    P_GAMMA,
    P_GROUND,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_KF,
    P_MASS,
    P_TAU,
    P_TAU_DOWN,
)
from firmware_model.crazyflie.rotation import quat_to_rotation

X_PX, X_PY, X_PZ, X_VX, X_VY, X_VZ = range(6)
X_QW, X_QX, X_QY, X_QZ = range(6, 10)
X_WX, X_WY, X_WZ = range(10, 13)
X_R1, X_R2, X_R3, X_R4 = range(13, 17)  # rotor speeds, rad/s
X_LANDED = 17
X_SIZE = 18

_SQRT1_2 = 0.7071067811865476


@cached_kernel
def _level_on_floor(x, p):
    # On the floor the legs hold the vehicle level: keep its yaw, drop roll/pitch and all motion.
    qw, qz = x[X_QW], x[X_QZ]
    yaw = math.atan2(2.0 * (qw * qz + x[X_QX] * x[X_QY]), 1.0 - 2.0 * (x[X_QY] * x[X_QY] + qz * qz))
    x[X_QW], x[X_QX], x[X_QY], x[X_QZ] = math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw)
    x[X_VX] = 0.0
    x[X_VY] = 0.0
    if x[X_VZ] < 0.0:
        x[X_VZ] = 0.0
    x[X_WX] = 0.0
    x[X_WY] = 0.0
    x[X_WZ] = 0.0
    x[X_PZ] = p[P_GROUND]
    x[X_LANDED] = 1.0


@cached_kernel
def dynamics_step(x, p, f_cmd, dt):
    """Advance the state ``x`` in place by ``dt`` s under per-motor thrust commands ``f_cmd`` (4, N)."""
    kf = p[P_KF]
    f1 = kf * x[X_R1] * x[X_R1]
    f2 = kf * x[X_R2] * x[X_R2]
    f3 = kf * x[X_R3] * x[X_R3]
    f4 = kf * x[X_R4] * x[X_R4]
    thrust = f1 + f2 + f3 + f4
    d = p[P_ARM] * _SQRT1_2
    tx = d * (-f1 - f2 + f3 + f4)
    ty = d * (-f1 + f2 + f3 - f4)
    tz = p[P_GAMMA] * (-f1 + f2 - f3 + f4)

    qw, qx, qy, qz = x[X_QW], x[X_QX], x[X_QY], x[X_QZ]
    # Rotation matrix body->lab (columns are the body axes in the lab frame).
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_to_rotation(qw, qx, qy, qz)

    vx, vy, vz = x[X_VX], x[X_VY], x[X_VZ]
    # Optional linear drag in the body frame (0 by default, as the paper's eq. 2).
    fbx = -p[P_DRAG_XY] * (r00 * vx + r10 * vy + r20 * vz)
    fby = -p[P_DRAG_XY] * (r01 * vx + r11 * vy + r21 * vz)
    fbz = thrust - p[P_DRAG_Z] * (r02 * vx + r12 * vy + r22 * vz)
    m = p[P_MASS]
    ax = (r00 * fbx + r01 * fby + r02 * fbz) / m
    ay = (r10 * fbx + r11 * fby + r12 * fbz) / m
    az = (r20 * fbx + r21 * fby + r22 * fbz) / m - p[P_G]

    on_floor = x[X_PZ] <= p[P_GROUND] + 1e-9
    if on_floor and az <= 0.0 and vz <= 0.0:
        _level_on_floor(x, p)
    else:
        x[X_PX] += vx * dt + 0.5 * ax * dt * dt
        x[X_PY] += vy * dt + 0.5 * ay * dt * dt
        x[X_PZ] += vz * dt + 0.5 * az * dt * dt
        x[X_VX] = vx + ax * dt
        x[X_VY] = vy + ay * dt
        x[X_VZ] = vz + az * dt
        # Euler's equation, I w' = tau - w x I w (paper eq. 2), diagonal inertia.
        ixx, iyy, izz = p[P_IXX], p[P_IYY], p[P_IZZ]
        wx, wy, wz = x[X_WX], x[X_WY], x[X_WZ]
        wx_n = wx + dt * (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
        wy_n = wy + dt * (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
        wz_n = wz + dt * (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
        x[X_WX], x[X_WY], x[X_WZ] = wx_n, wy_n, wz_n
        # q <- q * exp(w dt / 2): exact for the step's constant body rate.
        wn = math.sqrt(wx_n * wx_n + wy_n * wy_n + wz_n * wz_n)
        half = 0.5 * wn * dt
        if wn > 1e-12:
            s = math.sin(half) / wn
            dw, dx, dy, dz = math.cos(half), wx_n * s, wy_n * s, wz_n * s
            nw = qw * dw - qx * dx - qy * dy - qz * dz
            nx = qw * dx + qx * dw + qy * dz - qz * dy
            ny = qw * dy - qx * dz + qy * dw + qz * dx
            nz = qw * dz + qx * dy - qy * dx + qz * dw
            inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            x[X_QW], x[X_QX], x[X_QY], x[X_QZ] = nw * inv, nx * inv, ny * inv, nz * inv
        x[X_LANDED] = 0.0
        if x[X_PZ] < p[P_GROUND]:
            _level_on_floor(x, p)

    # Rotors: first-order lag of the rotor speed toward sqrt(F_cmd / k_f), faster up than down.
    if p[P_ALPHA_DT] != dt:  # the lag factors for this step, computed once per dt (the kernel's is fixed)
        p[P_ALPHA_UP] = 1.0 - math.exp(-dt / p[P_TAU])
        p[P_ALPHA_DOWN] = 1.0 - math.exp(-dt / p[P_TAU_DOWN])
        p[P_ALPHA_DT] = dt
    alpha_up = p[P_ALPHA_UP]
    alpha_down = p[P_ALPHA_DOWN]
    wmax = math.sqrt(p[P_FMAX] / kf)
    for i in range(4):
        f = f_cmd[i]
        if f < 0.0:
            f = 0.0
        wc = math.sqrt(f / kf)
        if wc > wmax:
            wc = wmax
        err = wc - x[X_R1 + i]
        x[X_R1 + i] += (alpha_up if err > 0.0 else alpha_down) * err
