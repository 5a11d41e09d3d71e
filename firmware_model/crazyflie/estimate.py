"""What the controller sees: the state estimate model (rate, latency, noise) and the external-estimate path.

Position and velocity reach a Crazyflie from outside (mocap over radio, then
the onboard Kalman filter), so they are the quantities that arrive late and
noisy; attitude and body rates come from the onboard IMU at the loop rate and
are passed through exact. ``EstimateModel()`` is ideal (every tick, no delay,
no noise), as in the paper's simulation; the paper's physical experiments had
10-25 ms of mocap + radio latency (8-26 ms measured with Crazyswarm), e.g.
``EstimateModel(rate_hz=100.0, latency_s=0.02, pos_noise_m=0.0005)``.
Mocap samples may be lost (``dropout``: the estimate holds the last one), and
setpoints may arrive late (``link_latency_s``, applied by the Simulator and
``simulate_track``); all of it is the lab profile's ``[estimate]`` table
(examples/paper_physical.toml).
The external path (``Simulator.use_external_estimate``) takes position and
velocity from the poses given to ``set_external_estimate`` (mocap via MAVLink
ODOMETRY or CRTP external pose) and, between two of them, dead-reckons from the
last one with the IMU, as the onboard filters do (the Crazyflie's Kalman
estimator predicts with accelerometer and gyro and corrects with extpos; PX4's
EKF2 the same with external vision). The IMU is modelled ideal (the true
acceleration): the estimate keeps the error the last pose had, its velocity error
growing into position, and does not freeze while the vehicle moves: a pose
held still would turn a mocap stall of a few hundred ms (a starved bridge)
into a fly-away.
``model = "kalman"`` (kalman.py) keeps the sampling above but gives each sample (or external pose) to
the firmware's Kalman filter as a measurement; the controllers then see the filter's output, its
attitude and a modelled IMU's filtered gyro. ``"direct"`` (the default) is everything above.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from firmware_model.crazyflie.commander import K_EHEAD, K_EREAD, K_EUNREAD, K_USE_EXT
from firmware_model.crazyflie.compiled import cached_kernel
from firmware_model.crazyflie.dynamics import X_PX, X_QW, X_VX, X_WX
from trajectories.errors import InputError

E_PX, E_PY, E_PZ, E_VX, E_VY, E_VZ, E_QW, E_QX, E_QY, E_QZ, E_WX, E_WY, E_WZ = range(13)
E_SIZE = 13
EM_DECIM, EM_LATENCY, EM_POS_NOISE, EM_VEL_NOISE, EM_DROPOUT = 0, 1, 2, 3, 4
# model = "kalman" (kalman.py): which estimator, the IMU's noise and bias, the mocap measurement's std and kind
EM_MODEL, EM_ACC_NOISE, EM_GYRO_NOISE, EM_ACC_BIAS, EM_GYRO_BIAS = 5, 6, 7, 8, 11
EM_EXT_POS_STD, EM_EXT_QUAT_STD, EM_POSE, EM_POSE_MEASURED_FIRST, EM_SIZE = 14, 15, 16, 17, 18
MODELS = ("direct", "kalman")  # [estimate] model; EM_MODEL is the index
MOCAP_KINDS = ("position", "pose")  # [estimate] mocap: what reaches the Kalman filter (extpos, extpose)
BUF_COLS = 11  # the sample ring buffer's columns: t, pos 3, vel 3, quat 4
# the external pose (EXT_PX/VX, received at EXT_T); EXT_NEW: not yet taken by the kernel, which then keeps its
# error against the true state (EXT_DP, EXT_DV) from tick time EXT_T0 on and dead-reckons with it
EXT_PX, EXT_VX, EXT_T, EXT_HAVE, EXT_NEW, EXT_DP, EXT_DV, EXT_T0 = 0, 3, 6, 7, 8, 9, 12, 15
# the pose's attitude (w, x, y, z) when it carried one (CRTP extpose): the Kalman filter's pose measurement
EXT_Q, EXT_HAVE_Q, EXT_SIZE = 16, 20, 21
EXTERNAL_TIMEOUT_S = 0.5  # external estimate older than this is invalid (BRIEF: estimate_valid)


@dataclass(frozen=True)
class EstimateModel:
    """Position/velocity estimate as the controller sees it (default: ideal)."""

    rate_hz: float = 1000.0  # Hz, samples per second (<= the 1 kHz physics rate)
    latency_s: float = 0.0  # s, from sampling to the controller
    pos_noise_m: float = 0.0  # m, white Gaussian std per axis
    vel_noise_mps: float = 0.0  # m/s, white Gaussian std per axis
    dropout: float = 0.0  # probability that a sample is lost (a mocap frame or radio packet); the estimate holds
    # s, host -> vehicle setpoint latency (radio): a setpoint takes effect this long after it is sent
    link_latency_s: float = 0.0
    # "direct": the samples above are the estimate (today's model); "kalman": they are the mocap measurements of
    # the firmware's Kalman filter (kalman.py), which predicts with the IMU below
    model: str = "direct"
    # kalman: the mocap sends its position (CRTP extpos) or its pose (extpose; its attitude the true one)
    mocap: str = "position"
    # kalman: measurement std the firmware gives the filter: crtp_localization_service.c extPosStdDev, extQuatStdDev
    ext_pos_std_m: float = 0.01  # m
    ext_quat_std_rad: float = 4.5e-3  # rad
    # kalman: IMU noise per 1 kHz sample before the firmware's low-pass, white Gaussian std per axis. Default: the
    # Bosch BMI088 datasheet's noise densities (accelerometer 175 ug/sqrt(Hz), gyro 0.014 deg/s/sqrt(Hz)) over a
    # 500 Hz bandwidth; propeller vibration in flight is larger (set it from a flight log).
    imu_acc_noise_mps2: float = 0.038  # m/s^2
    imu_gyro_noise_radps: float = 0.0055  # rad/s
    imu_acc_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s^2, body frame (after calibration)
    imu_gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, body frame (after calibration)

    def __post_init__(self) -> None:
        if not (isinstance(self.dropout, (int, float)) and 0.0 <= self.dropout < 1.0):
            raise InputError(f"estimate.dropout: must be in [0, 1), got {self.dropout!r}")
        if not (isinstance(self.link_latency_s, (int, float)) and 0.0 <= self.link_latency_s <= 1.0):
            raise InputError(f"estimate.link_latency_s: must be in [0, 1] s, got {self.link_latency_s!r}")
        if self.model not in MODELS:
            raise InputError(f"estimate.model: must be one of {', '.join(map(repr, MODELS))}, got {self.model!r}")
        if self.mocap not in MOCAP_KINDS:
            raise InputError(f"estimate.mocap: must be one of {', '.join(map(repr, MOCAP_KINDS))}, "
                             f"got {self.mocap!r}")
        for name in ("imu_acc_bias_mps2", "imu_gyro_bias_radps"):
            v = getattr(self, name)
            if (not isinstance(v, tuple) or len(v) != 3
                    or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                               for c in v)):
                raise InputError(f"estimate.{name}: must be a list of 3 finite numbers [x, y, z], got {v!r}")
        for name in ("ext_pos_std_m", "ext_quat_std_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0.0:
                raise InputError(f"estimate.{name}: must be a finite number > 0, got {v!r}")
        for name in ("rate_hz", "latency_s", "pos_noise_m", "vel_noise_mps", "imu_acc_noise_mps2",
                     "imu_gyro_noise_radps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0.0:
                raise InputError(f"estimate.{name}: must be a finite number >= 0, got {v!r}")
        if not 0.0 < self.rate_hz <= 1000.0:
            raise InputError(f"estimate.rate_hz: must be in (0, 1000], got {self.rate_hz!r}")
        if self.latency_s > 1.0:
            raise InputError(f"estimate.latency_s: must be <= 1 s, got {self.latency_s!r}")

    @classmethod
    def mocap_radio(cls) -> EstimateModel:
        """Return a model of the paper's physical set-up: mocap over radio at 100 Hz, 18 ms late, 0.5 mm noise.

        Latency: the middle of the paper's 10-25 ms (8-26 ms measured with
        Crazyswarm); 100 Hz: Crazyswarm's broadcast rate of mocap poses to the vehicles.
        """
        return cls(rate_hz=100.0, latency_s=0.018, pos_noise_m=0.0005, vel_noise_mps=0.0)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, object], where: str = "[estimate]") -> EstimateModel:
        """Return the model given by a TOML-like table; InputError naming ``where.key`` on a bad key or value."""
        names = {f.name for f in dataclasses.fields(cls)}
        out: dict[str, object] = {}
        for key, value in mapping.items():
            if key not in names:
                raise InputError(f"{where}.{key}: unknown estimate parameter (have: {', '.join(sorted(names))})")
            if key in ("model", "mocap"):
                if not isinstance(value, str):
                    raise InputError(f"{where}.{key}: must be a string in quotes, got {value!r}")
                out[key] = value
            elif key in ("imu_acc_bias_mps2", "imu_gyro_bias_radps"):
                if not isinstance(value, (list, tuple)):
                    raise InputError(f"{where}.{key}: must be a list of 3 numbers [x, y, z], got {value!r}")
                out[key] = tuple(value)
            elif isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{where}.{key}: must be a number, got {value!r}")
            else:
                out[key] = float(value)
        try:
            return cls(**out)  # type: ignore[arg-type]
        except InputError as exc:
            raise InputError(str(exc).replace("estimate", where, 1)) from None

    def to_array(self, dt: float) -> np.ndarray:
        """Return the flat model array the kernel reads (layout ``EM_*``) for physics step ``dt`` (s)."""
        a = np.zeros(EM_SIZE)
        a[EM_DECIM] = max(1, round(1.0 / (self.rate_hz * dt)))
        a[EM_LATENCY] = self.latency_s
        a[EM_POS_NOISE] = self.pos_noise_m
        a[EM_VEL_NOISE] = self.vel_noise_mps
        a[EM_DROPOUT] = self.dropout
        a[EM_MODEL] = MODELS.index(self.model)
        a[EM_ACC_NOISE] = self.imu_acc_noise_mps2
        a[EM_GYRO_NOISE] = self.imu_gyro_noise_radps
        a[EM_ACC_BIAS:EM_ACC_BIAS + 3] = self.imu_acc_bias_mps2
        a[EM_GYRO_BIAS:EM_GYRO_BIAS + 3] = self.imu_gyro_bias_radps
        a[EM_EXT_POS_STD] = self.ext_pos_std_m
        a[EM_EXT_QUAT_STD] = self.ext_quat_std_rad
        a[EM_POSE] = MOCAP_KINDS.index(self.mocap)
        a[EM_POSE_MEASURED_FIRST] = 1.0  # the Simulator sets it from the firmware release
        return a

    def buffer(self, dt: float) -> np.ndarray:
        """Return an empty sample ring buffer (rows t, pos, vel, quat) deep enough for the latency."""
        decim = max(1, round(1.0 / (self.rate_hz * dt)))
        depth = int(math.ceil(self.latency_s / (decim * dt))) + 4
        return np.zeros((depth, BUF_COLS))


@cached_kernel
def seed_noise(seed):
    """Seed the compiled kernel's noise generator (numba keeps its own, per process)."""
    np.random.seed(seed)


@cached_kernel
def estimate_init(x, est):
    """Fill ``est`` with the true state (a converged estimator)."""
    for i in range(3):
        est[E_PX + i] = x[X_PX + i]
        est[E_VX + i] = x[X_VX + i]
        est[E_WX + i] = x[X_WX + i]
    for i in range(4):
        est[E_QW + i] = x[X_QW + i]


@cached_kernel
def mocap_push(tick, t, x, em, ebuf, k):
    """Queue the mocap sample of tick ``tick`` (time ``t``, s) in ``ebuf`` when one is due and not lost."""
    nb = ebuf.shape[0]
    if tick % int(em[EM_DECIM]) == 0 and not (em[EM_DROPOUT] > 0.0 and np.random.random() < em[EM_DROPOUT]):
        h = int(k[K_EHEAD])
        ebuf[h, 0] = t
        sp, sv = em[EM_POS_NOISE], em[EM_VEL_NOISE]
        for i in range(3):
            ebuf[h, 1 + i] = x[X_PX + i] + (sp * np.random.standard_normal() if sp > 0.0 else 0.0)
            ebuf[h, 4 + i] = x[X_VX + i] + (sv * np.random.standard_normal() if sv > 0.0 else 0.0)
        for i in range(4):
            ebuf[h, 7 + i] = x[X_QW + i]
        k[K_EHEAD] = (h + 1) % nb
        k[K_EUNREAD] += 1.0


@cached_kernel
def estimate_update(tick, t, x, em, ebuf, k, ext, est):
    """Update ``est`` at physics tick ``tick`` (time ``t``, s) from the true state ``x``."""
    for i in range(4):
        est[E_QW + i] = x[X_QW + i]
    for i in range(3):
        est[E_WX + i] = x[X_WX + i]
    if k[K_USE_EXT] != 0.0:
        if ext[EXT_HAVE] == 0.0:  # none ever arrived: the estimate is invalid (Simulator.estimate_valid)
            for i in range(3):
                est[E_PX + i] = ext[EXT_PX + i]
                est[E_VX + i] = ext[EXT_VX + i]
        else:
            if ext[EXT_NEW] != 0.0:  # a pose arrived: the correction; its error is what the estimate now has
                for i in range(3):
                    ext[EXT_DP + i] = ext[EXT_PX + i] - x[X_PX + i]
                    ext[EXT_DV + i] = ext[EXT_VX + i] - x[X_VX + i]
                ext[EXT_T0] = t
                ext[EXT_NEW] = 0.0
            age = t - ext[EXT_T0]  # the prediction: an ideal IMU carries the estimate on from the last pose
            for i in range(3):
                est[E_VX + i] = x[X_VX + i] + ext[EXT_DV + i]
                est[E_PX + i] = x[X_PX + i] + ext[EXT_DP + i] + ext[EXT_DV + i] * age
        # Internal samples queued before the switch are stale: drop them, so switching back
        # holds the last external estimate until fresh internal samples are due.
        k[K_EREAD] = k[K_EHEAD]
        k[K_EUNREAD] = 0.0
        return
    mocap_push(tick, t, x, em, ebuf, k)
    nb = ebuf.shape[0]
    lat = em[EM_LATENCY]
    r = int(k[K_EREAD])
    while k[K_EUNREAD] > 0.0 and ebuf[r, 0] + lat <= t + 1e-9:
        for i in range(3):
            est[E_PX + i] = ebuf[r, 1 + i]
            est[E_VX + i] = ebuf[r, 4 + i]
        r = (r + 1) % nb
        k[K_EUNREAD] -= 1.0
    k[K_EREAD] = r
