"""The Crazyflie's error-state Kalman estimator (``[estimate] model = "kalman"``), ported from crazyflie-firmware.

Sources (tags 2026.08 and 2023.02; the same code but for the pose residual, see ``Release``):
src/modules/src/kalman_core/kalman_core.c (kalmanCoreInit, kalmanCoreScalarUpdate, predictDt,
addProcessNoiseDt, kalmanCoreFinalize, kalmanCoreExternalizeState), mm_position.c, mm_pose.c,
kalman_supervisor.c (the bounds), axis3fSubSampler.c, and the task loop of
src/modules/src/estimator/estimator_kalman.c (kalmanTask): every 1 kHz stabilizer tick the task
predicts if 10 ms have passed since the last prediction (PREDICT_RATE 100 Hz, with the mean of the
IMU samples since), adds process noise for the time since its last call, applies the queued
measurements (IMU samples are only accumulated), finalizes, resets the filter when a state leaves
the bounds, and externalizes the state, which the controllers read on the *next* tick
(estimatorKalman copies the task's last output and then wakes it).

State ``S``: position (lab frame), velocity (body frame), attitude error; ``q`` the attitude
(w, x, y, z), ``R`` its rotation matrix, ``P`` the 9x9 covariance. Float64 here where the
firmware computes in float32: tests/test_kalman_golden.py holds it within 0.1 mm / 1 mm/s of the
compiled filter on recorded streams.

The IMU (sensors_bmi088_bmp3xx.c): accelerometer in g and gyro in deg/s, each through the
firmware's 2-pole low-pass (filter.c lpf2p, 1 kHz; accelerometer 30 Hz, gyro 80 Hz, :140-141),
then enqueued to the estimator; the controllers see that filtered gyro. The true specific force
comes from the dynamics' velocity change over the tick; noise and bias are added before the filter
(``EstimateModel`` imu_* fields). 2026.08's drag terms (dragB_*, the center of pressure) are left
out: platform_defaults.h sets DRAG_B_X/Y/Z to 0 for the cf2, and 2023.02 has none.
``quadIsFlying`` is supervisor.c isFlyingCheck: a motor running within the last 2 s
(IS_FLYING_HYSTERESIS_THRESHOLD).

Everything lives in one flat float64 array ``kf`` (layout ``KF_*``), scratch matrices included:
the compiled loop allocates nothing (kernel.py).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_model.crazyflie.commander import K_ARMED, K_EHEAD, K_EREAD, K_EUNREAD, K_USE_EXT
from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.dynamics import X_PX, X_QW, X_VX, X_WX
from firmware_model.crazyflie.estimate import (
    E_PX,
    E_QW,
    E_VX,
    E_WX,
    EM_ACC_BIAS,
    EM_ACC_NOISE,
    EM_EXT_POS_STD,
    EM_EXT_QUAT_STD,
    EM_GYRO_BIAS,
    EM_GYRO_NOISE,
    EM_LATENCY,
    EM_POSE,
    EM_POSE_MEASURED_FIRST,
    EXT_HAVE_Q,
    EXT_NEW,
    EXT_PX,
    EXT_Q,
    mocap_push,
)
from firmware_model.crazyflie.params import P_G

# kalman_core_params_defaults.h (2026.08) / kalman_core.c kalmanCoreDefaultParams (2023.02): the same numbers.
STD_INIT_POS_XY = 100.0  # m, stdDevInitialPosition_xy
STD_INIT_POS_Z = 1.0  # m, stdDevInitialPosition_z
STD_INIT_VEL = 0.01  # m/s, stdDevInitialVelocity
STD_INIT_ATT_RP = 0.01  # rad, stdDevInitialAttitude_rollpitch
STD_INIT_ATT_YAW = 0.01  # rad, stdDevInitialAttitude_yaw (KALMAN_INITIAL_YAW_STD)
PROC_NOISE_ACC_XY = 0.5  # m/s^2, procNoiseAcc_xy
PROC_NOISE_ACC_Z = 1.0  # m/s^2, procNoiseAcc_z (not CONFIG_ESTIMATOR_KALMAN_GENERAL_PURPOSE)
PROC_NOISE_VEL = 0.0  # m/s, procNoiseVel
PROC_NOISE_POS = 0.0  # m, procNoisePos
PROC_NOISE_ATT = 0.0  # rad, procNoiseAtt
MEAS_NOISE_GYRO_RP = 0.1  # rad/s, measNoiseGyro_rollpitch
MEAS_NOISE_GYRO_YAW = 0.1  # rad/s, measNoiseGyro_yaw
ATTITUDE_REVERSION = 0.001  # attitudeReversion (2023.02: ROLLPITCH_ZERO_REVERSION, the same without a loco deck)
MAX_COVARIANCE = 100.0  # kalman_core.c
MIN_COVARIANCE = 1e-6
EPS = 1e-6
GRAVITY = 9.81  # m/s^2, physicalConstants.h GRAVITY_MAGNITUDE
MAX_POSITION = 100.0  # m, kalman_supervisor.c maxPosition
MAX_VELOCITY = 10.0  # m/s, kalman_supervisor.c maxVelocity
PREDICT_MS = 10  # ms, estimator_kalman.c PREDICTION_UPDATE_INTERVAL_MS = 1000 / RATE_100_HZ
FLYING_HYSTERESIS_MS = 2000  # ms, supervisor.c IS_FLYING_HYSTERESIS_THRESHOLD M2T(2000)
ACC_LPF_HZ = 30.0  # sensors_bmi088_bmp3xx.c ACCEL_LPF_CUTOFF_FREQ
GYRO_LPF_HZ = 80.0  # sensors_bmi088_bmp3xx.c GYRO_LPF_CUTOFF_FREQ
IMU_RATE_HZ = 1000.0  # lpf2pInit(..., 1000, ...)

# S indices (kalman_core.h kalmanCoreStateIdx_t)
S_X, S_PX, S_D0 = 0, 3, 6
# The kf array: S, q, R, P, initial quaternion, then the task's bookkeeping, the IMU, the output and scratch.
KF_S, KF_Q, KF_R, KF_P, KF_Q0 = 0, 9, 13, 22, 103
KF_UPDATED, KF_LAST_PRED, KF_LAST_NOISE, KF_NEXT_PRED = 107, 108, 109, 110  # flag; ms
KF_ACC_SUM, KF_ACC_N, KF_GYRO_SUM, KF_GYRO_N = 111, 114, 115, 118  # subsamplers (g, deg/s sums, counts)
KF_ACC_SUB, KF_GYRO_SUB = 119, 122  # the subsamples last finalized (m/s^2, rad/s)
KF_OUT = 125  # externalized: position (m), velocity (m/s, lab), quaternion (w, x, y, z): 10
KF_THRUST_MS = 135  # ms of the last tick with a motor running (-1: never)
KF_VPREV = 136  # m/s, the true velocity at the previous tick (specific force by difference)
KF_LPF = 139  # 6 axes (acc x y z, gyro x y z) x 2 delay elements
KF_LPF_ACC_C, KF_LPF_GYRO_C = 151, 156  # b0 b1 b2 a1 a2 of each
KF_IMU = 161  # this tick's filtered IMU: acc (g) 3, gyro (deg/s) 3 (what the estimator was given)
KF_MEAS = 167  # this tick's last measurement: kind (0 none, 1 position, 2 pose), pos 3, quat 4
KF_RESETS = 175  # times the bounds reset the filter
KF_TMP, KF_TMP2, KF_K = 176, 257, 338  # scratch: two 9x9 matrices, the gain
KF_RESET_PENDING, KF_INIT = 347, 348  # a bounds reset due at the next task run; initialX/Y/Z, initialYaw (4)
KF_SIZE = 352
MEAS_NONE, MEAS_POSITION, MEAS_POSE = 0.0, 1.0, 2.0
MODEL_KALMAN = 1.0  # em[EM_MODEL] of model = "kalman" (estimate.MODELS)


def kalman_state() -> np.ndarray:
    """Return a zeroed filter array (layout ``KF_*``)."""
    return np.zeros(KF_SIZE)


@cached_kernel
def _bound_symmetric(kf):
    # kalman_core.c: enforce symmetry, clamp to MAX_COVARIANCE, the diagonal to at least MIN_COVARIANCE
    for i in range(9):
        for j in range(i, 9):
            p = 0.5 * kf[KF_P + 9 * i + j] + 0.5 * kf[KF_P + 9 * j + i]
            if math.isnan(p) or p > MAX_COVARIANCE:
                p = MAX_COVARIANCE
            elif i == j and p < MIN_COVARIANCE:
                p = MIN_COVARIANCE
            kf[KF_P + 9 * i + j] = p
            kf[KF_P + 9 * j + i] = p


@cached_kernel
def _rotation(kf):
    # kalmanCoreFinalize: R from q
    q0, q1, q2, q3 = kf[KF_Q], kf[KF_Q + 1], kf[KF_Q + 2], kf[KF_Q + 3]
    r = KF_R
    kf[r] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3
    kf[r + 1] = 2 * q1 * q2 - 2 * q0 * q3
    kf[r + 2] = 2 * q1 * q3 + 2 * q0 * q2
    kf[r + 3] = 2 * q1 * q2 + 2 * q0 * q3
    kf[r + 4] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3
    kf[r + 5] = 2 * q2 * q3 - 2 * q0 * q1
    kf[r + 6] = 2 * q1 * q3 - 2 * q0 * q2
    kf[r + 7] = 2 * q2 * q3 + 2 * q0 * q1
    kf[r + 8] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3


@cached_kernel
def core_init(kf, x0, y0, z0, yaw, now_ms):
    """kalmanCoreInit with initialX/Y/Z ``x0 y0 z0`` (m) and initialYaw ``yaw`` (rad) at ``now_ms``; the task's
    subsamplers reset (estimatorKalmanInit) and its next prediction due now."""
    for i in range(KF_ACC_SUM, KF_OUT):
        kf[i] = 0.0
    for i in range(KF_S, KF_UPDATED):
        kf[i] = 0.0
    kf[KF_S], kf[KF_S + 1], kf[KF_S + 2] = x0, y0, z0
    kf[KF_Q0], kf[KF_Q0 + 3] = math.cos(yaw / 2), math.sin(yaw / 2)
    for i in range(4):
        kf[KF_Q + i] = kf[KF_Q0 + i]
    kf[KF_R], kf[KF_R + 4], kf[KF_R + 8] = 1.0, 1.0, 1.0
    for i, sd in enumerate((STD_INIT_POS_XY, STD_INIT_POS_XY, STD_INIT_POS_Z, STD_INIT_VEL, STD_INIT_VEL,
                            STD_INIT_VEL, STD_INIT_ATT_RP, STD_INIT_ATT_RP, STD_INIT_ATT_YAW)):
        kf[KF_P + 10 * i] = sd * sd
    kf[KF_UPDATED] = 0.0
    kf[KF_LAST_PRED] = now_ms
    kf[KF_LAST_NOISE] = now_ms
    kf[KF_NEXT_PRED] = now_ms


@cached_kernel
def scalar_update(kf, j, error, std):
    """kalmanCoreScalarUpdate with H the unit row on state ``j`` (every update this port needs)."""
    r = std * std
    hphr = r + kf[KF_P + 10 * j]
    for i in range(9):
        kf[KF_K + i] = kf[KF_P + 9 * i + j] / hphr
        kf[KF_S + i] += kf[KF_K + i] * error
    # P = (KH - I) P (KH - I)': with H = e_j, (KH - I) P has rows K_i P_j. - P_i.
    for i in range(9):
        for c in range(9):
            kf[KF_TMP + 9 * i + c] = kf[KF_K + i] * kf[KF_P + 9 * j + c] - kf[KF_P + 9 * i + c]
    for i in range(9):
        for c in range(9):
            kf[KF_P + 9 * i + c] = kf[KF_K + c] * kf[KF_TMP + 9 * i + j] - kf[KF_TMP + 9 * i + c]
    for i in range(9):
        for c in range(i, 9):
            v = kf[KF_K + i] * r * kf[KF_K + c]
            p = 0.5 * kf[KF_P + 9 * i + c] + 0.5 * kf[KF_P + 9 * c + i] + v
            if math.isnan(p) or p > MAX_COVARIANCE:
                p = MAX_COVARIANCE
            elif i == c and p < MIN_COVARIANCE:
                p = MIN_COVARIANCE
            kf[KF_P + 9 * i + c] = p
            kf[KF_P + 9 * c + i] = p
    kf[KF_UPDATED] = 1.0


@cached_kernel
def update_position(kf, px, py, pz, std):
    """mm_position.c kalmanCoreUpdateWithPosition: position (m, lab) with std ``std`` (m)."""
    scalar_update(kf, S_X, px - kf[KF_S + S_X], std)
    scalar_update(kf, S_X + 1, py - kf[KF_S + S_X + 1], std)
    scalar_update(kf, S_X + 2, pz - kf[KF_S + S_X + 2], std)


@cached_kernel
def update_pose(kf, px, py, pz, qw, qx, qy, qz, std_pos, std_quat, measured_first):
    """mm_pose.c kalmanCoreUpdateWithPose: position (m) and attitude (w, x, y, z) with stds (m, rad).

    The residual is q_measured * q_ekf^-1 (2026.08, ``measured_first``) or q_ekf^-1 * q_measured (2023.02).
    """
    update_position(kf, px, py, pz, std_pos)
    ew, ex, ey, ez = kf[KF_Q], -kf[KF_Q + 1], -kf[KF_Q + 2], -kf[KF_Q + 3]  # qinv of a unit quaternion
    if measured_first:
        aw, ax, ay, az, bw, bx, by, bz = qw, qx, qy, qz, ew, ex, ey, ez
    else:
        aw, ax, ay, az, bw, bx, by, bz = ew, ex, ey, ez, qw, qx, qy, qz
    # math3d.h qqmul(a, b), as written there (it is the Hamilton product b a)
    rx = aw * bx + az * by - ay * bz + ax * bw
    ry = -az * bx + aw * by + ax * bz + ay * bw
    rz = ay * bx - ax * by + aw * bz + az * bw
    rw = -ax * bx - ay * by - az * bz + aw * bw
    s = 2.0 / rw
    scalar_update(kf, S_D0, s * rx, std_quat)
    scalar_update(kf, S_D0 + 1, s * ry, std_quat)
    scalar_update(kf, S_D0 + 2, s * rz, std_quat)


@cached_kernel
def _apa(kf):
    # P = A P A' with A in KF_TMP (KF_TMP2: A P)
    for i in range(9):
        for c in range(9):
            acc = 0.0
            for m in range(9):
                acc += kf[KF_TMP + 9 * i + m] * kf[KF_P + 9 * m + c]
            kf[KF_TMP2 + 9 * i + c] = acc
    for i in range(9):
        for c in range(9):
            acc = 0.0
            for m in range(9):
                acc += kf[KF_TMP2 + 9 * i + m] * kf[KF_TMP + 9 * c + m]
            kf[KF_P + 9 * i + c] = acc


@cached_kernel
def _attitude_rotation(kf, d0, d1, d2):
    # the attitude-error block of A (predictDt and kalmanCoreFinalize): second order in d
    a = KF_TMP + 9 * 6 + 6
    kf[a] = 1 - d1 * d1 / 2 - d2 * d2 / 2
    kf[a + 1] = d2 + d0 * d1 / 2
    kf[a + 2] = -d1 + d0 * d2 / 2
    kf[a + 9] = -d2 + d0 * d1 / 2
    kf[a + 10] = 1 - d0 * d0 / 2 - d2 * d2 / 2
    kf[a + 11] = d0 + d1 * d2 / 2
    kf[a + 18] = d1 + d0 * d2 / 2
    kf[a + 19] = -d0 + d1 * d2 / 2
    kf[a + 20] = 1 - d0 * d0 / 2 - d1 * d1 / 2


@cached_kernel
def _predict_covariance(kf, gx, gy, gz, dt):
    # predictDt: the linearized dynamics A (drag 0), then P = A P A'
    for i in range(81):
        kf[KF_TMP + i] = 0.0
    for i in range(9):
        kf[KF_TMP + 10 * i] = 1.0
    r, s, a = KF_R, KF_S, KF_TMP
    spx, spy, spz = kf[s + 3], kf[s + 4], kf[s + 5]
    for i in range(3):  # position from body-frame velocity, and from attitude error
        ri0, ri1, ri2 = kf[r + 3 * i], kf[r + 3 * i + 1], kf[r + 3 * i + 2]
        kf[a + 9 * i + 3] = ri0 * dt
        kf[a + 9 * i + 4] = ri1 * dt
        kf[a + 9 * i + 5] = ri2 * dt
        kf[a + 9 * i + 6] = (spy * ri2 - spz * ri1) * dt
        kf[a + 9 * i + 7] = (-spx * ri2 + spz * ri0) * dt
        kf[a + 9 * i + 8] = (spx * ri1 - spy * ri0) * dt
    # body-frame velocity from body-frame velocity (A[row][col])
    kf[a + 9 * 4 + 3] = -gz * dt
    kf[a + 9 * 5 + 3] = gy * dt
    kf[a + 9 * 3 + 4] = gz * dt
    kf[a + 9 * 5 + 4] = -gx * dt
    kf[a + 9 * 3 + 5] = -gy * dt
    kf[a + 9 * 4 + 5] = gx * dt
    # body-frame velocity from attitude error
    r20, r21, r22 = kf[r + 6], kf[r + 7], kf[r + 8]
    kf[a + 9 * 4 + 6] = -GRAVITY * r22 * dt
    kf[a + 9 * 5 + 6] = GRAVITY * r21 * dt
    kf[a + 9 * 3 + 7] = GRAVITY * r22 * dt
    kf[a + 9 * 5 + 7] = -GRAVITY * r20 * dt
    kf[a + 9 * 3 + 8] = -GRAVITY * r21 * dt
    kf[a + 9 * 4 + 8] = GRAVITY * r20 * dt
    _attitude_rotation(kf, gx * dt / 2, gy * dt / 2, gz * dt / 2)
    _apa(kf)


@cached_kernel
def _quat_rotate(kf, v0, v1, v2):
    # rotate q by the rotation vector v (rad), as predictDt and kalmanCoreFinalize write it; not normalized
    angle = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) + EPS
    ca = math.cos(angle / 2.0)
    sa = math.sin(angle / 2.0)
    d0, d1, d2, d3 = ca, sa * v0 / angle, sa * v1 / angle, sa * v2 / angle
    q0, q1, q2, q3 = kf[KF_Q], kf[KF_Q + 1], kf[KF_Q + 2], kf[KF_Q + 3]
    kf[KF_TMP2] = d0 * q0 - d1 * q1 - d2 * q2 - d3 * q3
    kf[KF_TMP2 + 1] = d1 * q0 + d0 * q1 + d3 * q2 - d2 * q3
    kf[KF_TMP2 + 2] = d2 * q0 - d3 * q1 + d0 * q2 + d1 * q3
    kf[KF_TMP2 + 3] = d3 * q0 + d2 * q1 - d1 * q2 + d0 * q3


@cached_kernel
def _normalize_quat(kf):
    t0, t1, t2, t3 = kf[KF_TMP2], kf[KF_TMP2 + 1], kf[KF_TMP2 + 2], kf[KF_TMP2 + 3]
    norm = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + t3 * t3) + EPS
    kf[KF_Q], kf[KF_Q + 1], kf[KF_Q + 2], kf[KF_Q + 3] = t0 / norm, t1 / norm, t2 / norm, t3 / norm


@cached_kernel
def predict(kf, ax, ay, az, gx, gy, gz, dt, flying):
    """predictDt: acceleration (m/s^2, body) and gyro (rad/s) over ``dt`` s; in flight only the z accelerometer."""
    _predict_covariance(kf, gx, gy, gz, dt)
    s, r = KF_S, KF_R
    dt2 = dt * dt
    if flying:  # thrust only along body z: the accelerometer's x and y say nothing about the attitude
        ax, ay = 0.0, 0.0
    dx = kf[s + 3] * dt + ax * dt2 / 2.0
    dy = kf[s + 4] * dt + ay * dt2 / 2.0
    dz = kf[s + 5] * dt + az * dt2 / 2.0
    kf[s] += kf[r] * dx + kf[r + 1] * dy + kf[r + 2] * dz
    kf[s + 1] += kf[r + 3] * dx + kf[r + 4] * dy + kf[r + 5] * dz
    kf[s + 2] += kf[r + 6] * dx + kf[r + 7] * dy + kf[r + 8] * dz - GRAVITY * dt2 / 2.0
    px, py, pz = kf[s + 3], kf[s + 4], kf[s + 5]
    kf[s + 3] += dt * (ax + gz * py - gy * pz - GRAVITY * kf[r + 6])
    kf[s + 4] += dt * (ay - gz * px + gx * pz - GRAVITY * kf[r + 7])
    kf[s + 5] += dt * (az + gy * px - gx * py - GRAVITY * kf[r + 8])
    _quat_rotate(kf, dt * gx, dt * gy, dt * gz)
    if not flying:  # attitude reversion toward the initial attitude while on the ground
        keep = 1.0 - ATTITUDE_REVERSION
        for i in range(4):
            kf[KF_TMP2 + i] = keep * kf[KF_TMP2 + i] + ATTITUDE_REVERSION * kf[KF_Q0 + i]
    _normalize_quat(kf)
    kf[KF_UPDATED] = 1.0


@cached_kernel
def add_process_noise(kf, dt):
    """addProcessNoiseDt over ``dt`` s."""
    pxy = (PROC_NOISE_ACC_XY * dt * dt + PROC_NOISE_VEL * dt + PROC_NOISE_POS) ** 2
    pz = (PROC_NOISE_ACC_Z * dt * dt + PROC_NOISE_VEL * dt + PROC_NOISE_POS) ** 2
    vxy = (PROC_NOISE_ACC_XY * dt + PROC_NOISE_VEL) ** 2
    vz = (PROC_NOISE_ACC_Z * dt + PROC_NOISE_VEL) ** 2
    arp = (MEAS_NOISE_GYRO_RP * dt + PROC_NOISE_ATT) ** 2
    ay = (MEAS_NOISE_GYRO_YAW * dt + PROC_NOISE_ATT) ** 2
    for i, v in enumerate((pxy, pxy, pz, vxy, vxy, vz, arp, arp, ay)):
        kf[KF_P + 10 * i] += v
    _bound_symmetric(kf)


@cached_kernel
def finalize(kf):
    """kalmanCoreFinalize: fold the attitude error into q (and rotate P) when it is large enough; R from q."""
    if kf[KF_UPDATED] == 0.0:
        return
    v0, v1, v2 = kf[KF_S + 6], kf[KF_S + 7], kf[KF_S + 8]
    if ((abs(v0) > 0.1e-3 or abs(v1) > 0.1e-3 or abs(v2) > 0.1e-3)
            and (abs(v0) < 10 and abs(v1) < 10 and abs(v2) < 10)):
        _quat_rotate(kf, v0, v1, v2)
        _normalize_quat(kf)
        for i in range(81):
            kf[KF_TMP + i] = 0.0
        for i in range(6):
            kf[KF_TMP + 10 * i] = 1.0
        _attitude_rotation(kf, v0 / 2, v1 / 2, v2 / 2)
        _apa(kf)
    _rotation(kf)
    kf[KF_S + 6] = 0.0
    kf[KF_S + 7] = 0.0
    kf[KF_S + 8] = 0.0
    _bound_symmetric(kf)
    kf[KF_UPDATED] = 0.0


@cached_kernel
def within_bounds(kf):
    """kalman_supervisor.c kalmanSupervisorIsStateWithinBounds."""
    for i in range(3):
        if abs(kf[KF_S + i]) > MAX_POSITION or abs(kf[KF_S + 3 + i]) > MAX_VELOCITY:
            return False
    return True


@cached_kernel
def externalize(kf):
    """kalmanCoreExternalizeState: position, velocity rotated to the lab frame, quaternion into ``KF_OUT``."""
    s, r, o = KF_S, KF_R, KF_OUT
    for i in range(3):
        kf[o + i] = kf[s + i]
        kf[o + 3 + i] = kf[r + 3 * i] * kf[s + 3] + kf[r + 3 * i + 1] * kf[s + 4] + kf[r + 3 * i + 2] * kf[s + 5]
    for i in range(4):
        kf[o + 6 + i] = kf[KF_Q + i]


@cached_kernel
def task_predict(kf, now_ms, flying):
    """The first half of a kalmanTask run: a pending bounds reset, the prediction if due, the process noise."""
    if kf[KF_RESET_PENDING] != 0.0:  # resetEstimation: estimatorKalmanInit, the task's next prediction kept
        core_init(kf, kf[KF_INIT], kf[KF_INIT + 1], kf[KF_INIT + 2], kf[KF_INIT + 3], now_ms)
        kf[KF_RESET_PENDING] = 0.0
        kf[KF_RESETS] += 1.0
    if now_ms >= kf[KF_NEXT_PRED]:
        for o, n, sub, conv in ((KF_ACC_SUM, KF_ACC_N, KF_ACC_SUB, GRAVITY),
                                (KF_GYRO_SUM, KF_GYRO_N, KF_GYRO_SUB, math.pi / 180.0)):
            if kf[n] > 0.0:  # axis3fSubSamplerFinalize
                for i in range(3):
                    kf[sub + i] = kf[o + i] * conv / kf[n]
                    kf[o + i] = 0.0
                kf[n] = 0.0
        dt = (now_ms - kf[KF_LAST_PRED]) / 1000.0
        predict(kf, kf[KF_ACC_SUB], kf[KF_ACC_SUB + 1], kf[KF_ACC_SUB + 2], kf[KF_GYRO_SUB], kf[KF_GYRO_SUB + 1],
                kf[KF_GYRO_SUB + 2], dt, flying)
        kf[KF_LAST_PRED] = now_ms
        kf[KF_NEXT_PRED] = now_ms + PREDICT_MS
    dt = (now_ms - kf[KF_LAST_NOISE]) / 1000.0
    if dt > 0.0:
        add_process_noise(kf, dt)
        kf[KF_LAST_NOISE] = now_ms


@cached_kernel
def task_imu(kf, ax, ay, az, gx, gy, gz):
    """Queue one IMU sample (acc in g, gyro in deg/s): axis3fSubSamplerAccumulate on each."""
    kf[KF_ACC_SUM] += ax
    kf[KF_ACC_SUM + 1] += ay
    kf[KF_ACC_SUM + 2] += az
    kf[KF_ACC_N] += 1.0
    kf[KF_GYRO_SUM] += gx
    kf[KF_GYRO_SUM + 1] += gy
    kf[KF_GYRO_SUM + 2] += gz
    kf[KF_GYRO_N] += 1.0


@cached_kernel
def task_finish(kf):
    """The second half of a kalmanTask run: finalize, the bounds check (a reset at the next run), externalize."""
    finalize(kf)
    if not within_bounds(kf):
        kf[KF_RESET_PENDING] = 1.0
    externalize(kf)


@cached_kernel
def _lpf_coefficients(kf, o, fc):
    # filter.c lpf2pSetCutoffFreq
    ohm = math.tan(math.pi / (IMU_RATE_HZ / fc))
    cq = math.cos(math.pi / 4.0)
    c = 1.0 + 2.0 * cq * ohm + ohm * ohm
    kf[o] = ohm * ohm / c
    kf[o + 1] = 2.0 * kf[o]
    kf[o + 2] = kf[o]
    kf[o + 3] = 2.0 * (ohm * ohm - 1.0) / c
    kf[o + 4] = (1.0 - 2.0 * cq * ohm + ohm * ohm) / c


@cached_kernel
def _lpf(kf, axis, c, sample):
    # filter.c lpf2pApply
    d = KF_LPF + 2 * axis
    d0 = sample - kf[d] * kf[c + 3] - kf[d + 1] * kf[c + 4]
    if not math.isfinite(d0):
        d0 = sample
    out = d0 * kf[c] + kf[d] * kf[c + 1] + kf[d + 1] * kf[c + 2]
    kf[d + 1] = kf[d]
    kf[d] = d0
    return out


@cached_kernel
def kalman_init(kf, x, flying, now_ms):
    """Start the filter on the true state ``x`` (a converged estimator) at ``now_ms``; ``flying``: motors running."""
    qw, qx, qy, qz = x[X_QW], x[X_QW + 1], x[X_QW + 2], x[X_QW + 3]
    yaw = math.atan2(2 * (qx * qy + qw * qz), qw * qw + qx * qx - qy * qy - qz * qz)
    kf[KF_INIT], kf[KF_INIT + 1], kf[KF_INIT + 2], kf[KF_INIT + 3] = x[X_PX], x[X_PX + 1], x[X_PX + 2], yaw
    core_init(kf, x[X_PX], x[X_PX + 1], x[X_PX + 2], yaw, now_ms)
    for i in range(4):
        kf[KF_Q + i] = x[X_QW + i]
    _rotation(kf)
    for i in range(3):  # body-frame velocity: R' v
        kf[KF_S + 3 + i] = (kf[KF_R + i] * x[X_VX] + kf[KF_R + 3 + i] * x[X_VX + 1]
                            + kf[KF_R + 6 + i] * x[X_VX + 2])
        kf[KF_VPREV + i] = x[X_VX + i]
    kf[KF_RESET_PENDING] = 0.0
    kf[KF_RESETS] = 0.0
    kf[KF_THRUST_MS] = now_ms if flying else -1.0
    externalize(kf)
    _lpf_coefficients(kf, KF_LPF_ACC_C, ACC_LPF_HZ)
    _lpf_coefficients(kf, KF_LPF_GYRO_C, GYRO_LPF_HZ)
    for axis in range(6):  # each filter at rest on the present reading: hover, 1 g along body z, no rotation
        c = KF_LPF_ACC_C if axis < 3 else KF_LPF_GYRO_C
        reading = kf[KF_R + 6 + axis] if axis < 3 else math.degrees(x[X_WX + axis - 3])
        kf[KF_LPF + 2 * axis] = kf[KF_LPF + 2 * axis + 1] = reading / (1.0 + kf[c + 3] + kf[c + 4])


@cached_kernel
def imu_sample(x, p, em, kf, dt):
    """Write this tick's filtered IMU reading (acc g, gyro deg/s) into ``KF_IMU``, from the true state ``x``."""
    g = p[P_G]
    qw, qx, qy, qz = x[X_QW], x[X_QW + 1], x[X_QW + 2], x[X_QW + 3]
    f0 = (x[X_VX] - kf[KF_VPREV]) / dt  # specific force in the lab frame: acceleration plus gravity
    f1 = (x[X_VX + 1] - kf[KF_VPREV + 1]) / dt
    f2 = (x[X_VX + 2] - kf[KF_VPREV + 2]) / dt + g
    for i in range(3):
        kf[KF_VPREV + i] = x[X_VX + i]
    # body = R(q)' f
    b0 = (1 - 2 * (qy * qy + qz * qz)) * f0 + 2 * (qx * qy + qw * qz) * f1 + 2 * (qx * qz - qw * qy) * f2
    b1 = 2 * (qx * qy - qw * qz) * f0 + (1 - 2 * (qx * qx + qz * qz)) * f1 + 2 * (qy * qz + qw * qx) * f2
    b2 = 2 * (qx * qz + qw * qy) * f0 + 2 * (qy * qz - qw * qx) * f1 + (1 - 2 * (qx * qx + qy * qy)) * f2
    na, ng = em[EM_ACC_NOISE], em[EM_GYRO_NOISE]
    for i, b in enumerate((b0, b1, b2)):
        a = b + em[EM_ACC_BIAS + i] + (na * np.random.standard_normal() if na > 0.0 else 0.0)
        kf[KF_IMU + i] = _lpf(kf, i, KF_LPF_ACC_C, a / g)
    for i in range(3):
        w = x[X_WX + i] + em[EM_GYRO_BIAS + i] + (ng * np.random.standard_normal() if ng > 0.0 else 0.0)
        kf[KF_IMU + 3 + i] = _lpf(kf, 3 + i, KF_LPF_GYRO_C, math.degrees(w))


@cached_kernel
def _measure(kf, em, kind, px, py, pz, qw, qx, qy, qz):
    kf[KF_MEAS] = kind
    kf[KF_MEAS + 1], kf[KF_MEAS + 2], kf[KF_MEAS + 3] = px, py, pz
    kf[KF_MEAS + 4], kf[KF_MEAS + 5], kf[KF_MEAS + 6], kf[KF_MEAS + 7] = qw, qx, qy, qz
    if kind == MEAS_POSE:
        update_pose(kf, px, py, pz, qw, qx, qy, qz, em[EM_EXT_POS_STD], em[EM_EXT_QUAT_STD],
                    em[EM_POSE_MEASURED_FIRST] != 0.0)
    else:
        update_position(kf, px, py, pz, em[EM_EXT_POS_STD])


@cached_kernel
def kalman_update(tick, t, dt, x, p, em, ebuf, k, ext, est, kf, fcmd):
    """One stabilizer tick of the Kalman estimator: ``est`` gets the task's last output and this tick's gyro.

    Mocap reaches the filter as the estimate model samples it (rate, latency, noise, dropout: estimate.py),
    or, with the external estimate in use, as each external pose arrives (an extpose when it carries an
    attitude, else an extpos).
    """
    for i in range(3):
        est[E_PX + i] = kf[KF_OUT + i]
        est[E_VX + i] = kf[KF_OUT + 3 + i]
    for i in range(4):
        est[E_QW + i] = kf[KF_OUT + 6 + i]
    now_ms = float(tick)
    if k[K_ARMED] != 0.0 and fcmd[0] + fcmd[1] + fcmd[2] + fcmd[3] > 0.0:
        kf[KF_THRUST_MS] = now_ms
    flying = kf[KF_THRUST_MS] >= 0.0 and now_ms - kf[KF_THRUST_MS] < FLYING_HYSTERESIS_MS
    imu_sample(x, p, em, kf, dt)
    for i in range(3):
        est[E_WX + i] = math.radians(kf[KF_IMU + 3 + i])
    task_predict(kf, now_ms, flying)
    task_imu(kf, kf[KF_IMU], kf[KF_IMU + 1], kf[KF_IMU + 2], kf[KF_IMU + 3], kf[KF_IMU + 4], kf[KF_IMU + 5])
    kf[KF_MEAS] = MEAS_NONE
    kind = MEAS_POSE if em[EM_POSE] != 0.0 else MEAS_POSITION
    if k[K_USE_EXT] != 0.0:
        if ext[EXT_NEW] != 0.0:  # an extpose (it has an attitude) or an extpos
            _measure(kf, em, MEAS_POSE if ext[EXT_HAVE_Q] != 0.0 else MEAS_POSITION, ext[EXT_PX], ext[EXT_PX + 1],
                     ext[EXT_PX + 2], ext[EXT_Q], ext[EXT_Q + 1], ext[EXT_Q + 2], ext[EXT_Q + 3])
            ext[EXT_NEW] = 0.0
        k[K_EREAD] = k[K_EHEAD]  # internal samples queued before the switch are stale (estimate_update)
        k[K_EUNREAD] = 0.0
    else:
        mocap_push(tick, t, x, em, ebuf, k)
        nb = ebuf.shape[0]
        r = int(k[K_EREAD])
        while k[K_EUNREAD] > 0.0 and ebuf[r, 0] + em[EM_LATENCY] <= t + 1e-9:
            _measure(kf, em, kind, ebuf[r, 1], ebuf[r, 2], ebuf[r, 3], ebuf[r, 7], ebuf[r, 8], ebuf[r, 9],
                     ebuf[r, 10])
            r = (r + 1) % nb
            k[K_EUNREAD] -= 1.0
        k[K_EREAD] = r
    task_finish(kf)


@cached_kernel
def replay(kf, init, imu, flying, meas, std_pos, std_quat, measured_first, out):
    """Run a recorded stream through the filter alone, tick n at n ms; ``out[n]``: position, velocity (lab).

    ``init``: initialX/Y/Z (m), initialYaw (rad), then the attitude (w, x, y, z) and body-frame velocity (m/s)
    of a converged filter; ``imu`` (N, 6): acc (g), gyro (deg/s); ``flying`` (N,); ``meas`` (N, 8): kind
    (``MEAS_*``), position (m), quaternion. tools/kalman_golden.py runs the compiled firmware on the same.
    """
    core_init(kf, init[0], init[1], init[2], init[3], 0.0)
    for i in range(4):
        kf[KF_INIT + i] = init[i]
        kf[KF_Q + i] = init[4 + i]
    _rotation(kf)
    for i in range(3):
        kf[KF_S + 3 + i] = init[8 + i]
    kf[KF_NEXT_PRED] = 0.0
    kf[KF_RESET_PENDING] = 0.0
    for n in range(imu.shape[0]):
        task_predict(kf, float(n), flying[n] != 0)
        task_imu(kf, imu[n, 0], imu[n, 1], imu[n, 2], imu[n, 3], imu[n, 4], imu[n, 5])
        if meas[n, 0] == MEAS_POSITION:
            update_position(kf, meas[n, 1], meas[n, 2], meas[n, 3], std_pos)
        elif meas[n, 0] == MEAS_POSE:
            update_pose(kf, meas[n, 1], meas[n, 2], meas[n, 3], meas[n, 4], meas[n, 5], meas[n, 6], meas[n, 7],
                        std_pos, std_quat, measured_first)
        task_finish(kf)
        for i in range(6):
            out[n, i] = kf[KF_OUT + i]
