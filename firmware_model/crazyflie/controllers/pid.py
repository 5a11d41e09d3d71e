"""controller_pid of crazyflie-firmware: the cascaded PID, re-written as compiled scalar code.

Cascade (controller_pid.c, position_controller_pid.c, attitude_pid_controller.c):
position PID (100 Hz) -> velocity setpoint (limit VelMax * 1.1) -> velocity PID
(100 Hz) -> roll/pitch setpoint (deg, limit 20) and thrust = vz_pid * 1000 +
thrustBase, floored at thrustMin, no tilt compensation -> attitude PID (deg,
500 Hz) -> rate PID (deg/s, 500 Hz, int16 outputs) -> legacy mixer (PWM).
The position setpoint's velocity and acceleration are never read: with
mode.x/y/z = modeAbs the firmware overwrites the velocity setpoint with the
position PID's output, so feedforward is ignored, as on the real vehicle.
Each PID is pid.c: derivative on the measurement, optional 2-pole low-pass on
it (filter.c lpf2p; enabled 20 Hz for position/velocity, off for attitude),
integral clamp iLimit, output clamp outputLimit (0 = none). The PIDs, their
filters and the attitude from the quaternion are computed in float32 steps
(mixer.f32), in the firmware's order: its integrators accumulate float32
roundings, and a float64 model drifts from them by an int16 count now and then,
which the 8-bit motor limit cycle grows to millimetres over a long flight. Angles follow the
firmware's legacy convention: pitch positive nose up (state pitch = -pitch,
pitch rate = -gyro.y, kalman_core.c / controller_pid.c).

Release 2023.02 (release.py; the law flags after the gains, ``G_LAW``): the
derivative is the error's (a setpoint step kicks it), the yaw error wrapped but
its difference not; a reset zeroes the previous error and keeps the derivative
filters and the roll/pitch setpoints; a setpoint mode change resets nothing. The
velocity PIDs thus also run through a stop (the null setpoint: velocity 0), since
their filters carry what they saw into the next flight.
"""

from __future__ import annotations

import math
import sys

from firmware_model.crazyflie import kernel
from firmware_model.crazyflie.commander import MODE_LEVEL, MODE_STOP, SP_MODE, SP_VX, SP_X, SP_Y, SP_YAW, SP_Z
from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.estimate import (
    E_PX,
    E_PY,
    E_PZ,
    E_QW,
    E_QX,
    E_QY,
    E_QZ,
    E_VX,
    E_VY,
    E_VZ,
    E_WX,
    E_WY,
    E_WZ,
)
from firmware_model.crazyflie.gains import FirmwareParam, Gain, ParamType
from firmware_model.crazyflie.mixer import (
    CTL_MODE,
    CTL_PITCH,
    CTL_ROLL,
    CTL_THRUST,
    CTL_YAW,
    MODE_LEGACY,
    f32,
    saturate_int16,
)
from firmware_model.crazyflie.release import L_PID_D_ON_ERROR, L_PID_RESET_FILTERS, L_PID_RESET_ON_MODE

NAME = "pid"
USES_FEEDFORWARD = False
_SRC = "platform_defaults_cf2.h"


def _axis(prefix: str, kp: float, ki: float, kd: float, ilim: float, sym: str) -> tuple[Gain, ...]:
    return (
        Gain(f"{prefix}_KP", kp, "", f"{_SRC} {sym}_KP"),
        Gain(f"{prefix}_KI", ki, "", f"{_SRC} {sym}_KI"),
        Gain(f"{prefix}_KD", kd, "", f"{_SRC} {sym}_KD"),
        Gain(f"{prefix}_ILIM", ilim, "", f"{_SRC} {sym}_INTEGRATION_LIMIT" if ilim != 5000.0
             else "pid.h DEFAULT_PID_INTEGRATION_LIMIT"),
    )


GAINS: tuple[Gain, ...] = (
    *_axis("CF_PID_XY", 2.0, 0.0, 0.0, 5000.0, "PID_POS_X"),
    *_axis("CF_PID_Z", 2.0, 0.5, 0.0, 5000.0, "PID_POS_Z"),
    *_axis("CF_PID_VXY", 25.0, 1.0, 0.0, 5000.0, "PID_VEL_X"),
    *_axis("CF_PID_VZ", 25.0, 15.0, 0.0, 5000.0, "PID_VEL_Z"),
    *_axis("CF_PID_RP", 6.0, 3.0, 0.0, 20.0, "PID_ROLL"),
    *_axis("CF_PID_YAW", 6.0, 1.0, 0.35, 360.0, "PID_YAW"),
    *_axis("CF_PID_RPR", 250.0, 500.0, 2.5, 33.3, "PID_ROLL_RATE"),
    *_axis("CF_PID_YAWR", 120.0, 16.7, 0.0, 166.7, "PID_YAW_RATE"),
    Gain("CF_PID_RP_LIM", 20.0, "deg", f"{_SRC} PID_VEL_ROLL_MAX / PID_VEL_PITCH_MAX"),
    Gain("CF_PID_VXY_MAX", 1.0, "m/s", f"{_SRC} PID_POS_VEL_X_MAX"),
    Gain("CF_PID_VZ_MAX", 1.0, "m/s", f"{_SRC} PID_POS_VEL_Z_MAX"),
    Gain("CF_PID_THR_BASE", 36000.0, "PWM", f"{_SRC} PID_VEL_THRUST_BASE"),
    Gain("CF_PID_THR_MIN", 20000.0, "PWM", f"{_SRC} PID_VEL_THRUST_MIN"),
    Gain("CF_PID_POS_FC", 20.0, "Hz", "platform_defaults.h PID_POS_XY_FILT_CUTOFF (enabled)"),
    Gain("CF_PID_VEL_FC", 20.0, "Hz", "platform_defaults.h PID_VEL_XY_FILT_CUTOFF (enabled)"),
)


def _fw_axis(group: str, axis: str, gain: str, suffixes: tuple[str, ...] = ("Kp", "Ki", "Kd")
             ) -> tuple[FirmwareParam, ...]:
    """Return the kp, ki, kd parameters of one firmware axis (``posCtlPid.xKp``), holding ``gain``_KP, _KI, _KD."""
    return tuple(FirmwareParam(f"{group}.{axis}{s}", f"{gain}_{s.strip('_').upper()}") for s in suffixes)


_ATT = ("_kp", "_ki", "_kd")
# The firmware's parameters for these gains, in its TOC order (crazyflie-firmware 2a18fc299d7b:
# position_controller_pid.c groups posCtlPid and velCtlPid, attitude_pid_controller.c pid_attitude and
# pid_rate). The *Kff feed-forward gains and the filter switches have no emulated counterpart; the
# ILIM gains and the 20 Hz cutoffs are compile-time constants in the firmware (no parameter).
FIRMWARE: tuple[FirmwareParam, ...] = (
    *_fw_axis("posCtlPid", "x", "CF_PID_XY"), *_fw_axis("posCtlPid", "y", "CF_PID_XY"),
    *_fw_axis("posCtlPid", "z", "CF_PID_Z"),
    FirmwareParam("posCtlPid.thrustBase", "CF_PID_THR_BASE", ParamType.UINT16),
    FirmwareParam("posCtlPid.thrustMin", "CF_PID_THR_MIN", ParamType.UINT16),
    FirmwareParam("posCtlPid.rLimit", "CF_PID_RP_LIM"), FirmwareParam("posCtlPid.pLimit", "CF_PID_RP_LIM"),
    FirmwareParam("posCtlPid.xVelMax", "CF_PID_VXY_MAX"), FirmwareParam("posCtlPid.yVelMax", "CF_PID_VXY_MAX"),
    FirmwareParam("posCtlPid.zVelMax", "CF_PID_VZ_MAX"),
    *_fw_axis("velCtlPid", "vx", "CF_PID_VXY"), *_fw_axis("velCtlPid", "vy", "CF_PID_VXY"),
    *_fw_axis("velCtlPid", "vz", "CF_PID_VZ"),
    *_fw_axis("pid_attitude", "roll", "CF_PID_RP", _ATT), *_fw_axis("pid_attitude", "pitch", "CF_PID_RP", _ATT),
    *_fw_axis("pid_attitude", "yaw", "CF_PID_YAW", _ATT),
    *_fw_axis("pid_rate", "roll", "CF_PID_RPR", _ATT), *_fw_axis("pid_rate", "pitch", "CF_PID_RPR", _ATT),
    *_fw_axis("pid_rate", "yaw", "CF_PID_YAWR", _ATT),
)


# Gain array offsets (4 numbers per PID axis: kp, ki, kd, ilim).
G_XY, G_Z, G_VXY, G_VZ, G_RP, G_YAW, G_RPR, G_YAWR = 0, 4, 8, 12, 16, 20, 24, 28
G_RP_LIM, G_VXY_MAX, G_VZ_MAX, G_THR_BASE, G_THR_MIN, G_POS_FC, G_VEL_FC = range(32, 39)
G_LAW = len(GAINS)  # the firmware release's law flags (release.L_*) follow the gains

# State: 12 PID axes x 10 numbers, then the cascade's memory.
_AX = 10
A_X, A_Y, A_Z, A_VX, A_VY, A_VZ, A_R, A_P, A_YW, A_RR, A_PR, A_YR = (i * _AX for i in range(12))
S_ATT_R, S_ATT_P, S_ATT_Y, S_RATE_R, S_RATE_P, S_RATE_Y, S_THRUST, S_PREV_MODE = range(120, 128)
# What position_controller_pid.c's log group posCtl reads, kept as the firmware keeps them (statics, written at
# 100 Hz, untouched by a reset): the position PIDs' desired values (body-yaw-aligned x, y; z), the velocity PIDs'
# (body-yaw-aligned vx, vy; vz), and the estimate rotated into the yaw frame (state_body_x/y/vx/vy).
S_DES_X, S_DES_Y, S_DES_Z, S_DES_VX, S_DES_VY, S_DES_VZ, S_BODY_X, S_BODY_Y, S_BODY_VX, S_BODY_VY = range(128, 138)
STATE_SIZE = 138

POS_DT = 0.01  # s, POSITION_RATE 100 Hz (stabilizer_types.h)
ATT_DT = 0.002  # s, ATTITUDE_RATE 500 Hz
VEL_MAX_OVERHEAD = 1.10  # position_controller_pid.c velMaxOverhead
RP_LIMIT_OVERHEAD = 1.10  # rpLimitOverhead
THRUST_SCALE = 1000.0  # thrustScale
VZ_OUTPUT_LIMIT = (65535 // 2) / THRUST_SCALE  # UINT16_MAX / 2 / thrustScale (integer division first, as C)


@cached_kernel
def _filter_init(s, o, fs, fc, enable):
    # filter.c lpf2pSetCutoffFreq: 2-pole Butterworth, bilinear transform, in float32 as the firmware.
    s[o + 2] = 0.0
    s[o + 3] = 0.0
    s[o + 9] = 1.0 if (enable and fc > 0.0) else 0.0
    if s[o + 9] == 0.0:
        return
    pi = f32(math.pi)
    ohm = f32(math.tan(f32(pi / f32(f32(fs) / f32(fc)))))
    cq = f32(math.cos(f32(pi / 4.0)))
    oo = f32(ohm * ohm)
    c = f32(f32(1.0 + f32(f32(2.0 * cq) * ohm)) + oo)
    s[o + 4] = f32(oo / c)
    s[o + 5] = f32(2.0 * s[o + 4])
    s[o + 6] = s[o + 4]
    s[o + 7] = f32(f32(2.0 * f32(oo - 1.0)) / c)
    s[o + 8] = f32(f32(f32(1.0 - f32(f32(2.0 * cq) * ohm)) + oo) / c)


@cached_kernel
def _pid(g, go, s, o, desired, measured, dt, olimit, is_yaw):
    # pid.c pidUpdate, each operation in float32 as the firmware's (kff = 0 in every default, so the
    # feedforward term is omitted). s[o + 1]: the previous measurement, or (2023.02, derivative on the
    # error) the previous error.
    desired = f32(desired)
    measured = f32(measured)
    err = f32(desired - measured)
    if is_yaw:
        if err > 180.0:
            err = f32(err - 360.0)
        elif err < -180.0:
            err = f32(err + 360.0)
    out = f32(f32(g[go]) * err)
    on_error = g[G_LAW + L_PID_D_ON_ERROR] != 0.0
    delta = f32(err - s[o + 1]) if on_error else -f32(measured - s[o + 1])
    if is_yaw and not on_error:
        if delta > 180.0:
            delta = f32(delta - 360.0)
        elif delta < -180.0:
            delta = f32(delta + 360.0)
    dt32 = f32(dt)
    deriv = f32(delta / dt32)
    if s[o + 9] != 0.0:
        d0 = f32(f32(deriv - f32(s[o + 2] * s[o + 7])) - f32(s[o + 3] * s[o + 8]))
        if not math.isfinite(d0):
            d0 = deriv
        deriv = f32(f32(f32(d0 * s[o + 4]) + f32(s[o + 2] * s[o + 5])) + f32(s[o + 3] * s[o + 6]))
        s[o + 3] = s[o + 2]
        s[o + 2] = d0
    if math.isnan(deriv):
        deriv = 0.0
    out = f32(out + f32(f32(g[go + 2]) * deriv))
    s[o] = f32(s[o] + f32(err * dt32))
    ilim = f32(g[go + 3])
    if ilim != 0.0:
        s[o] = min(max(s[o], -ilim), ilim)
    out = f32(out + f32(f32(g[go + 1]) * s[o]))
    if olimit != 0.0:
        lim = f32(olimit)
        out = min(max(out, -lim), lim)
    s[o + 1] = err if on_error else measured
    return out


@cached_kernel
def _euler_deg(est):
    # kalman_core.c kalmanCoreExternalizeState, in float32 (the state is float): roll, pitch, yaw (deg),
    # then the legacy pitch sign.
    w, x, y, z = f32(est[E_QW]), f32(est[E_QX]), f32(est[E_QY]), f32(est[E_QZ])
    ww, xx, yy, zz = f32(w * w), f32(x * x), f32(y * y), f32(z * z)
    yaw = f32(math.atan2(f32(2.0 * f32(f32(x * y) + f32(w * z))), f32(f32(f32(ww + xx) - yy) - zz)))
    sp = f32(-2.0 * f32(f32(x * z) - f32(w * y)))
    pitch = f32(math.asin(min(max(sp, -1.0), 1.0)))
    roll = f32(math.atan2(f32(2.0 * f32(f32(y * z) + f32(w * x))), f32(f32(f32(ww - xx) - yy) + zz)))
    k = f32(180.0 / f32(math.pi))
    return f32(roll * k), -f32(pitch * k), f32(yaw * k)


@cached_kernel
def _cap_angle(a):
    while a > 180.0:
        a -= 360.0
    while a < -180.0:
        a += 360.0
    return a


@cached_kernel
def _reinit(g, s, est):
    # controllerPidReinitialize: positionControllerResetAllPID/filters, attitudeControllerResetAllPID.
    roll, pitch, yaw = _euler_deg(est)
    for o, prev in ((A_X, est[E_PX]), (A_Y, est[E_PY]), (A_Z, est[E_PZ]), (A_VX, 0.0), (A_VY, 0.0), (A_VZ, 0.0),
                    (A_R, roll), (A_P, pitch), (A_YW, yaw), (A_RR, 0.0), (A_PR, 0.0), (A_YR, 0.0)):
        s[o] = 0.0
        s[o + 1] = prev
    for o in (A_X, A_Y, A_Z):
        _filter_init(s, o, 100.0, g[G_POS_FC], True)
    for o in (A_VX, A_VY, A_VZ):
        _filter_init(s, o, 100.0, g[G_VEL_FC], True)
    for o in (A_R, A_P, A_YW, A_RR, A_PR, A_YR):
        _filter_init(s, o, 500.0, 0.0, False)  # ATTITUDE_LPF_ENABLE, ATTITUDE_RATE_LPF_ENABLE = false
    s[S_ATT_R] = roll
    s[S_ATT_P] = pitch


@cached_kernel
def _reset_pids(s):
    # 2023.02 attitudeControllerResetAllPID + positionControllerResetAllPID: pid.c pidReset zeroes the
    # integral and the previous error; the derivative filters keep their memory.
    for i in range(12):
        s[i * _AX] = 0.0
        s[i * _AX + 1] = 0.0


@cached_kernel
def reset(g, s, est):
    """Reset the controller state ``s`` to a fresh start at estimate ``est``."""
    for i in range(STATE_SIZE):
        s[i] = 0.0
    _reinit(g, s, est)
    if g[G_LAW + L_PID_D_ON_ERROR] != 0.0:
        _reset_pids(s)  # 2023.02 pidInit: the previous error starts at 0
    s[S_ATT_Y] = _euler_deg(est)[2]
    s[S_PREV_MODE] = -1.0


@cached_kernel
def _stop_velocity(tick, est, g, s, yaw):
    # 2023.02 under the null setpoint: positionController runs the velocity PIDs on a zero velocity setpoint
    # (mode.x/y/z disabled), which moves their derivative filters; the attitude block then takes the null
    # setpoint's roll/pitch (0) and the zero thrust resets the PIDs but not the filters.
    if tick % 10 == 0:
        cy = math.cos(math.radians(yaw))
        sy = math.sin(math.radians(yaw))
        lim = g[G_RP_LIM]
        _pid(g, G_VXY, s, A_VX, 0.0, est[E_VX] * cy + est[E_VY] * sy, POS_DT, lim * RP_LIMIT_OVERHEAD, False)
        _pid(g, G_VXY, s, A_VY, 0.0, -est[E_VX] * sy + est[E_VY] * cy, POS_DT, lim * RP_LIMIT_OVERHEAD, False)
        _pid(g, G_VZ, s, A_VZ, 0.0, est[E_VZ], POS_DT, VZ_OUTPUT_LIMIT, False)
    if tick % 2 == 0:
        s[S_ATT_R] = 0.0
        s[S_ATT_P] = 0.0


@cached_kernel
def control(tick, sp, est, g, s, ctl):
    """Run controller_pid at physics tick ``tick``: read setpoint ``sp`` and estimate ``est``, write ``ctl``."""
    ctl[CTL_MODE] = MODE_LEGACY
    mode = sp[SP_MODE]
    if mode != s[S_PREV_MODE] and g[G_LAW + L_PID_RESET_ON_MODE] != 0.0:
        _reinit(g, s, est)  # setpointModeChanged -> controllerPidReinitialize ("to prevent control bump")
    s[S_PREV_MODE] = mode
    roll, pitch, yaw = _euler_deg(est)
    if mode == MODE_STOP:
        s[S_THRUST] = 0.0
        if g[G_LAW + L_PID_RESET_FILTERS] == 0.0:
            _stop_velocity(tick, est, g, s, yaw)
    else:
        att_tick = tick % 2 == 0
        if att_tick and mode != MODE_LEVEL:
            s[S_ATT_Y] = _cap_angle(math.degrees(sp[SP_YAW]))  # mode.yaw = modeAbs
        if tick % 10 == 0:
            cy = math.cos(math.radians(yaw))
            sy = math.sin(math.radians(yaw))
            # level-out (mode.x/y disabled, velocity_body false): the setpoint's world velocity, yaw-rotated
            vsx = sp[SP_VX] * cy + sp[SP_VX + 1] * sy
            vsy = sp[SP_VX + 1] * cy - sp[SP_VX] * sy
            if mode != MODE_LEVEL:
                bx = sp[SP_X] * cy + sp[SP_Y] * sy
                by = -sp[SP_X] * sy + sp[SP_Y] * cy
                ex = est[E_PX] * cy + est[E_PY] * sy
                ey = -est[E_PX] * sy + est[E_PY] * cy
                vsx = _pid(g, G_XY, s, A_X, bx, ex, POS_DT, g[G_VXY_MAX] * VEL_MAX_OVERHEAD, False)
                vsy = _pid(g, G_XY, s, A_Y, by, ey, POS_DT, g[G_VXY_MAX] * VEL_MAX_OVERHEAD, False)
                s[S_DES_X] = bx
                s[S_DES_Y] = by
                s[S_BODY_X] = ex
                s[S_BODY_Y] = ey
            vsz = _pid(g, G_Z, s, A_Z, sp[SP_Z], est[E_PZ], POS_DT, max(g[G_VZ_MAX], 0.5) * VEL_MAX_OVERHEAD, False)
            # velocityController
            lim = g[G_RP_LIM]
            bvx = est[E_VX] * cy + est[E_VY] * sy
            bvy = -est[E_VX] * sy + est[E_VY] * cy
            s[S_DES_Z] = sp[SP_Z]
            s[S_DES_VX] = vsx
            s[S_DES_VY] = vsy
            s[S_DES_VZ] = vsz
            s[S_BODY_VX] = bvx
            s[S_BODY_VY] = bvy
            ptch = -_pid(g, G_VXY, s, A_VX, vsx, bvx, POS_DT, lim * RP_LIMIT_OVERHEAD, False)
            rll = -_pid(g, G_VXY, s, A_VY, vsy, bvy, POS_DT, lim * RP_LIMIT_OVERHEAD, False)
            s[S_ATT_R] = min(max(rll, -lim), lim)
            s[S_ATT_P] = min(max(ptch, -lim), lim)
            raw = _pid(g, G_VZ, s, A_VZ, vsz, est[E_VZ], POS_DT, VZ_OUTPUT_LIMIT, False)
            thr = f32(f32(f32(raw) * THRUST_SCALE) + g[G_THR_BASE])  # float32 steps, as the firmware's
            if thr < g[G_THR_MIN]:
                thr = g[G_THR_MIN]
            s[S_THRUST] = f32(min(max(thr, 0.0), 65535.0))  # control_t.thrust: a float32
        if att_tick:
            if mode == MODE_LEVEL:
                s[S_ATT_R] = 0.0  # supervisorOverrideSetpoint: mode.x/y disabled, attitude 0
                s[S_ATT_P] = 0.0
            s[S_RATE_R] = _pid(g, G_RP, s, A_R, s[S_ATT_R], roll, ATT_DT, 0.0, False)
            s[S_RATE_P] = _pid(g, G_RP, s, A_P, s[S_ATT_P], pitch, ATT_DT, 0.0, False)
            s[S_RATE_Y] = _pid(g, G_YAW, s, A_YW, s[S_ATT_Y], yaw, ATT_DT, 0.0, True)
            gx = math.degrees(est[E_WX])
            gy = -math.degrees(est[E_WY])
            gz = math.degrees(est[E_WZ])
            ctl[CTL_ROLL] = saturate_int16(f32(_pid(g, G_RPR, s, A_RR, s[S_RATE_R], gx, ATT_DT, 0.0, False)))
            ctl[CTL_PITCH] = saturate_int16(f32(_pid(g, G_RPR, s, A_PR, s[S_RATE_P], gy, ATT_DT, 0.0, False)))
            ctl[CTL_YAW] = -saturate_int16(f32(_pid(g, G_YAWR, s, A_YR, s[S_RATE_Y], gz, ATT_DT, 0.0, False)))
    ctl[CTL_THRUST] = s[S_THRUST]
    if s[S_THRUST] == 0.0:
        ctl[CTL_ROLL] = 0.0
        ctl[CTL_PITCH] = 0.0
        ctl[CTL_YAW] = 0.0
        if g[G_LAW + L_PID_RESET_FILTERS] != 0.0:
            _reinit(g, s, est)
        else:
            _reset_pids(s)
        s[S_ATT_Y] = yaw


# The compiled loop bound to this controller (kernel.bind; kernel.py says why it is per module).
run_ticks, run_track = kernel.bind(sys.modules[__name__])
