"""Golden vectors of the firmware's Kalman estimator: record mocap + IMU streams, run them through the compiled filter.

Usage (development tool, like tools/firmware_golden.py; the firmware sources are not in this repository)::

    python tools/kalman_golden.py --firmware /tmp/cf-2026.08 --tag 2026.08 -o tests/data/kalman_golden_2026.08.npz

The stream: trial S2-T4 flown by the emulated Crazyflie (pid, ``[estimate] model = "kalman"``, mocap at
100 Hz 18 ms late with 0.5 mm noise, the default IMU noise), recorded tick by tick as the estimator is given
it (``kalman.KF_IMU``, ``KF_MEAS``, the supervisor's flying flag); then mocap is cut out for
``DROPOUT_S``, and from ``POSE_FROM_S`` on each sample is sent as a pose (mm_pose.c) instead of a
position (mm_position.c). The compiled filter: kalman_core.c, mm_position.c, mm_pose.c,
kalman_supervisor.c and axis3fSubSampler.c from the checkout, unchanged, with a stand-in arm_math.h
(plain loops for the CMSIS matrix functions, libm for arm_sqrt/cos/sin; the checkouts carry no CMSIS) and
a harness that runs estimator_kalman.c's task loop (kalmanTask: reset, predict every 10 ms, process
noise, queued measurements, finalize, bounds, externalize). Stored: the stream (float32, as the firmware
receives it) and the compiled filter's position and velocity every tick.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DURATION_S = 6.0  # s of the trial recorded (the file stays small: < 300 kB)
START_S = 2.0  # s into the trial
DROPOUT_S = (2.5, 2.9)  # s (stream time): no mocap
POSE_FROM_S = 3.5  # s: poses from here on
INCLUDES = ("src/modules/interface", "src/modules/interface/kalman_core", "src/utils/interface",
            "src/utils/interface/lighthouse", "src/modules/interface/controller", "src/modules/interface/estimator",
            "src/config", "src/platform/interface", "src/hal/interface", "src/drivers/interface")

ARM_MATH_H = r"""
/* A stand-in for CMSIS-DSP's arm_math.h: the functions kalman_core.c reaches through cf_math.h. */
#pragma once
#include <math.h>
#include <stdint.h>
typedef float float32_t;
#define PI 3.14159265358979f /* arm_math.h */
typedef enum { ARM_MATH_SUCCESS = 0, ARM_MATH_SIZE_MISMATCH = -3, ARM_MATH_SINGULAR = -5 } arm_status;
typedef struct { uint16_t numRows; uint16_t numCols; float32_t *pData; } arm_matrix_instance_f32;
static inline arm_status arm_mat_trans_f32(const arm_matrix_instance_f32 *a, arm_matrix_instance_f32 *b) {
  for (int i = 0; i < a->numRows; i++) for (int j = 0; j < a->numCols; j++)
    b->pData[j * a->numRows + i] = a->pData[i * a->numCols + j];
  return ARM_MATH_SUCCESS;
}
static inline arm_status arm_mat_mult_f32(const arm_matrix_instance_f32 *a, const arm_matrix_instance_f32 *b,
                                          arm_matrix_instance_f32 *c) {
  for (int i = 0; i < a->numRows; i++) for (int j = 0; j < b->numCols; j++) {
    float32_t s = 0.0f;
    for (int k = 0; k < a->numCols; k++) s += a->pData[i * a->numCols + k] * b->pData[k * b->numCols + j];
    c->pData[i * c->numCols + j] = s;
  }
  return ARM_MATH_SUCCESS;
}
static inline arm_status arm_mat_scale_f32(const arm_matrix_instance_f32 *a, float32_t s, arm_matrix_instance_f32 *b) {
  for (int i = 0; i < a->numRows * a->numCols; i++) b->pData[i] = a->pData[i] * s;
  return ARM_MATH_SUCCESS;
}
static inline arm_status arm_mat_inverse_f32(const arm_matrix_instance_f32 *a, arm_matrix_instance_f32 *b) {
  return ARM_MATH_SINGULAR; /* unused by the position and pose updates */
}
static inline arm_status arm_sqrt_f32(float32_t in, float32_t *out) { *out = sqrtf(in); return ARM_MATH_SUCCESS; }
static inline float32_t arm_cos_f32(float32_t x) { return cosf(x); }
static inline float32_t arm_sin_f32(float32_t x) { return sinf(x); }
"""

HARNESS_C = r"""
#include <string.h>
#include <stdbool.h>
#include "kalman_core.h"
#include "kalman_supervisor.h"
#include "mm_position.h"
#include "mm_pose.h"
#include "axis3fSubSampler.h"
#include "physicalConstants.h"

void assertFail(char *exp, char *file, int line) {}

static kalmanCoreData_t core;
static kalmanCoreParams_t params;
static Axis3fSubSampler_t accS, gyroS;
static uint32_t nextPredictionMs;
static bool resetEstimation;

static void kalmanInit(uint32_t nowMs) { /* estimatorKalmanInit */
  axis3fSubSamplerInit(&accS, GRAVITY_MAGNITUDE);
  axis3fSubSamplerInit(&gyroS, DEG_TO_RAD);
  kalmanCoreInit(&core, &params, nowMs);
}

/* initialX/Y/Z, initialYaw; then the attitude q (w x y z) and body velocity of a converged filter. */
void h_init(const double* in, unsigned int nowMs) {
  kalmanCoreDefaultParams(&params);
  params.initialX = in[0]; params.initialY = in[1]; params.initialZ = in[2]; params.initialYaw = in[3];
  kalmanInit(nowMs);
  for (int i = 0; i < 4; i++) core.q[i] = in[4 + i];
  float q0 = core.q[0], q1 = core.q[1], q2 = core.q[2], q3 = core.q[3];
  core.R[0][0] = q0 * q0 + q1 * q1 - q2 * q2 - q3 * q3;
  core.R[0][1] = 2 * q1 * q2 - 2 * q0 * q3;
  core.R[0][2] = 2 * q1 * q3 + 2 * q0 * q2;
  core.R[1][0] = 2 * q1 * q2 + 2 * q0 * q3;
  core.R[1][1] = q0 * q0 - q1 * q1 + q2 * q2 - q3 * q3;
  core.R[1][2] = 2 * q2 * q3 - 2 * q0 * q1;
  core.R[2][0] = 2 * q1 * q3 - 2 * q0 * q2;
  core.R[2][1] = 2 * q2 * q3 + 2 * q0 * q1;
  core.R[2][2] = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3;
  for (int i = 0; i < 3; i++) core.S[KC_STATE_PX + i] = in[8 + i];
  nextPredictionMs = nowMs;
  resetEstimation = false;
}

/* One kalmanTask run. imu: acc (g) gyro (deg/s); m: kind (1 position, 2 pose), pos 3, quat 4 (w x y z);
   out: position 3, velocity 3 (lab), quaternion 4, resets so far. */
static int resets = 0;
void h_step(unsigned int nowMs, int flying, const float* imu, const float* m, double stdPos, double stdQuat,
            double* out) {
  if (resetEstimation) { kalmanInit(nowMs); resetEstimation = false; resets++; }
  if (nowMs >= nextPredictionMs) {
    axis3fSubSamplerFinalize(&accS);
    axis3fSubSamplerFinalize(&gyroS);
#ifdef LAYOUT_2023
    kalmanCorePredict(&core, &accS.subSample, &gyroS.subSample, nowMs, flying);
#else
    kalmanCorePredict(&core, &params, &accS.subSample, &gyroS.subSample, nowMs, flying);
#endif
    nextPredictionMs = nowMs + 10;
  }
  kalmanCoreAddProcessNoise(&core, &params, nowMs);
  Axis3f acc = {.x = imu[0], .y = imu[1], .z = imu[2]};
  Axis3f gyro = {.x = imu[3], .y = imu[4], .z = imu[5]};
  axis3fSubSamplerAccumulate(&gyroS, &gyro);
  axis3fSubSamplerAccumulate(&accS, &acc);
  if (m[0] == 1.0f) {
    positionMeasurement_t p; memset(&p, 0, sizeof(p));
    for (int i = 0; i < 3; i++) p.pos[i] = m[1 + i];
    p.stdDev = stdPos;
    kalmanCoreUpdateWithPosition(&core, &p);
  } else if (m[0] == 2.0f) {
    poseMeasurement_t p; memset(&p, 0, sizeof(p));
    for (int i = 0; i < 3; i++) p.pos[i] = m[1 + i];
    p.quat.w = m[4]; p.quat.x = m[5]; p.quat.y = m[6]; p.quat.z = m[7];
    p.stdDevPos = stdPos; p.stdDevQuat = stdQuat;
    kalmanCoreUpdateWithPose(&core, &p);
  }
  kalmanCoreFinalize(&core);
  if (!kalmanSupervisorIsStateWithinBounds(&core)) resetEstimation = true;
  state_t st; memset(&st, 0, sizeof(st));
  kalmanCoreExternalizeState(&core, &st, &acc);
  out[0] = st.position.x; out[1] = st.position.y; out[2] = st.position.z;
  out[3] = st.velocity.x; out[4] = st.velocity.y; out[5] = st.velocity.z;
  out[6] = st.attitudeQuaternion.w; out[7] = st.attitudeQuaternion.x;
  out[8] = st.attitudeQuaternion.y; out[9] = st.attitudeQuaternion.z; out[10] = resets;
}
"""


def sources(fw: Path) -> list[Path]:
    """Return the estimator sources of checkout ``fw`` (2026.08's or 2023.02's layout)."""
    kc = fw / "src/modules/src/kalman_core"
    return [kc / "kalman_core.c", kc / "mm_position.c", kc / "mm_pose.c",
            fw / "src/modules/src/kalman_supervisor.c", fw / "src/modules/src/axis3fSubSampler.c"]


def build(fw: Path, workdir: Path) -> Path:
    """Compile the estimator of checkout ``fw`` with the harness in ``workdir``; return the library's path."""
    gen = workdir / "generated"
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "autoconf.h").write_text("#define CONFIG_PLATFORM_CF2 1\n#define CONFIG_CRAZYFLIE_21_PLUS 1\n")
    (gen / "arm_math.h").write_text(ARM_MATH_H)
    (workdir / "harness.c").write_text(HARNESS_C)
    core = (fw / "src/modules/src/kalman_core/kalman_core.c").read_text()
    defs = [] if "const kalmanCoreParams_t *params, Axis3f *acc" in core else ["-DLAYOUT_2023"]
    lib = workdir / "libkalman.so"
    cmd = ["gcc", "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-DUNIT_TEST_MODE", "-w", *defs,
           f"-I{gen}", *[f"-I{fw / d}" for d in INCLUDES], *map(str, sources(fw)), str(workdir / "harness.c"),
           "-lm", "-o", str(lib)]
    subprocess.run(cmd, check=True)
    return lib


class CompiledKalman:
    """The compiled firmware estimator, driven tick by tick through ctypes."""

    def __init__(self, fw: Path) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="cf_kalman_")
        self.lib = ctypes.CDLL(str(build(fw, Path(self._tmp.name))))
        dp, fp = ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_float)
        self.lib.h_init.argtypes = (dp, ctypes.c_uint)
        self.lib.h_step.argtypes = (ctypes.c_uint, ctypes.c_int, fp, fp, ctypes.c_double, ctypes.c_double, dp)

    def run(self, init: np.ndarray, imu: np.ndarray, flying: np.ndarray, meas: np.ndarray, std_pos: float,
            std_quat: float) -> np.ndarray:
        """Return (N, 11) outputs (position, velocity, quaternion, resets) of the stream, tick n at n ms."""
        self.lib.h_init(np.ascontiguousarray(init, dtype=np.float64).ctypes.data_as(ctypes.POINTER(ctypes.c_double)),
                        0)
        imu32 = np.ascontiguousarray(imu, dtype=np.float32)
        meas32 = np.ascontiguousarray(meas, dtype=np.float32)
        out = np.zeros((imu.shape[0], 11))
        o = (ctypes.c_double * 11)()
        fp = ctypes.POINTER(ctypes.c_float)
        for n in range(imu.shape[0]):
            self.lib.h_step(n, int(flying[n]), imu32[n].ctypes.data_as(fp), meas32[n].ctypes.data_as(fp),
                            std_pos, std_quat, o)
            out[n] = o[:]
        return out


def record(tag: str) -> dict[str, np.ndarray]:
    """Return the stream of a simulated S2-T4 flight (release ``tag``): init, imu, flying, meas per tick."""
    from firmware_model.crazyflie.commander import K_TICK
    from firmware_model.crazyflie.dynamics import X_VX
    from firmware_model.crazyflie.estimate import EstimateModel
    from firmware_model.crazyflie.kalman import KF_IMU, KF_MEAS, KF_Q, KF_S, KF_THRUST_MS, MEAS_POSE, MEAS_POSITION
    from firmware_model.crazyflie.params import crazyflie2
    from firmware_model.crazyflie.simulator import Simulator
    from trajectories.dataset import load_bundled

    tr = load_bundled("S2-T4")
    em = EstimateModel(model="kalman", rate_hz=100.0, latency_s=0.018, pos_noise_m=0.0005)
    sim = Simulator(dataclasses.replace(crazyflie2(), firmware=tag), "pid", em, seed=7)
    t = np.asarray(tr.t)
    ref = np.c_[np.asarray(tr.x), np.zeros_like(t), 1.0 + np.asarray(tr.z) - float(tr.z[0])]
    j0 = int(np.searchsorted(t, START_S))
    sim.reset(pos=tuple(ref[j0]), flying=True)
    sim.step(1000)  # settle on the first point; the stream starts from this state
    x, kf = sim._x, sim._kf
    q = kf[KF_Q:KF_Q + 4]
    init = np.r_[kf[KF_S:KF_S + 3], np.arctan2(2 * (q[1] * q[2] + q[0] * q[3]), 1 - 2 * (q[2] ** 2 + q[3] ** 2)),
                 q, kf[KF_S + 3:KF_S + 6]]  # the filter's own state after the settle, fresh covariances
    n = int(DURATION_S * 1000)
    imu, flying, meas = np.zeros((n, 6)), np.zeros(n, dtype=np.uint8), np.zeros((n, 8))
    truth = np.zeros((n, 6))
    t_start = sim.t
    for i in range(n):
        tt = t_start + i * 1e-3
        j = min(int(np.searchsorted(t, t[j0] + (tt - t_start), side="right")) - 1, len(t) - 1)
        sim.set_setpoint(tuple(ref[j]))
        now = float(sim._k[K_TICK])
        sim.step(1)
        imu[i] = kf[KF_IMU:KF_IMU + 6]
        flying[i] = 1 if kf[KF_THRUST_MS] >= 0 and now - kf[KF_THRUST_MS] < 2000 else 0
        meas[i] = kf[KF_MEAS:KF_MEAS + 8]
        truth[i, :3], truth[i, 3:] = x[0:3], x[X_VX:X_VX + 3]
    ts = np.arange(n) * 1e-3
    cut = (ts >= DROPOUT_S[0]) & (ts < DROPOUT_S[1])
    meas[cut] = 0.0
    meas[(ts >= POSE_FROM_S) & (meas[:, 0] == MEAS_POSITION), 0] = MEAS_POSE
    return {"init": init, "imu": imu.astype(np.float32), "flying": flying, "meas": meas.astype(np.float32),
            "truth": truth}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--firmware", type=Path, required=True, help="a crazyflie-firmware checkout at a release tag")
    ap.add_argument("--tag", required=True, help="the checkout's tag (a key of firmware_model.crazyflie.release)")
    ap.add_argument("-o", "--out", type=Path, required=True)
    a = ap.parse_args(argv)
    from firmware_model.crazyflie.estimate import EstimateModel
    em = EstimateModel()
    stream = record(a.tag)
    fw = CompiledKalman(a.firmware)
    out = fw.run(stream["init"], stream["imu"], stream["flying"], stream["meas"], em.ext_pos_std_m,
                 em.ext_quat_std_rad)
    commit = subprocess.run(["git", "-C", str(a.firmware), "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    meta = {"tag": a.tag, "commit": commit, "trial": "S2-T4", "start_s": START_S, "duration_s": DURATION_S,
            "dropout_s": list(DROPOUT_S), "pose_from_s": POSE_FROM_S, "std_pos_m": em.ext_pos_std_m,
            "std_quat_rad": em.ext_quat_std_rad, "mocap": "100 Hz, 18 ms late, 0.5 mm noise"}
    np.savez_compressed(a.out, init=stream["init"], imu=stream["imu"], flying=stream["flying"],
                        meas=stream["meas"], pos=out[:, 0:3].astype(np.float32), vel=out[:, 3:6].astype(np.float32),
                        resets=out[:, 10], meta=np.array(json.dumps(meta)))
    err = np.abs(out[:, :3] - stream["truth"][:, :3]).max()
    print(f"{a.out}: {out.shape[0]} ticks, compiled filter vs truth max |pos err| {err * 1e3:.2f} mm, "
          f"{a.out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
