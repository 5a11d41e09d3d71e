"""The position and velocity variances the firmware's Kalman filter logs (kalman.varX .. kalman.varPZ).

The emulator flies on its estimate model (firmware_model.crazyflie.estimate), not on the firmware's
extended Kalman filter (issue 23, item 2), so there is no filter covariance to log. A Kalman
filter's covariance does not depend on the values it is fed, only on when and how noisy they are,
so this module carries what the firmware's would be for the same updates, per axis, over the
position and velocity block of kalman_core.c's state:

- start-up and every write of ``kalman.resetEstimation`` (estimatorKalmanInit): the initial
  variances of kalman_core_params_defaults.h, stdDevInitialPosition_xy 100 m, _z 1 m,
  stdDevInitialVelocity 0.01 m/s, squared;
- prediction at PREDICT_RATE, 100 Hz (estimator_kalman.c): position += velocity dt, level attitude;
- process noise every 1 ms loop (kalmanCoreAddProcessNoise): (procNoiseAcc dt^2)^2 on position and
  (procNoiseAcc dt)^2 on velocity, procNoiseAcc_xy 0.5 and _z 1.0 m/s^2 (the defaults of a build
  without CONFIG_ESTIMATOR_KALMAN_GENERAL_PURPOSE), procNoiseVel = procNoisePos = 0;
- a scalar position update per external position or pose (kalmanCoreUpdateWithPosition through
  kalmanCoreScalarUpdate, Joseph form), standard deviation locSrv.extPosStdDev, 0.01 m;
- every diagonal term bounded to [1e-6, 100], the others above by 100 (kalmanCoreFinalize:
  MIN_COVARIANCE, MAX_COVARIANCE).

Left out: the velocity is the body frame's in the firmware, and its variance couples with the
attitude error's through gravity while the vehicle tilts; here the attitude is level.
"""

from __future__ import annotations

INITIAL_STD_POS_XY = 100.0  # m, stdDevInitialPosition_xy
INITIAL_STD_POS_Z = 1.0  # m, stdDevInitialPosition_z
INITIAL_STD_VEL = 0.01  # m/s, stdDevInitialVelocity
PROC_NOISE_ACC = (0.5, 0.5, 1.0)  # m/s^2, procNoiseAcc_xy, _xy, _z
EXT_POS_STD = 0.01  # m, locSrv.extPosStdDev (crtp_localization_service.c)
PREDICT_DT = 0.01  # s, 1 / PREDICT_RATE
LOOP_DT = 0.001  # s, the estimator task's loop, where process noise is added
PREDICT_LOOPS = 10  # loops per prediction
MIN_COVARIANCE, MAX_COVARIANCE = 1e-6, 100.0


class KalmanCovariance:
    """Per axis (x, y, z) the 2x2 covariance of position and velocity, stepped as the firmware steps it."""

    def __init__(self) -> None:
        self.p: list[list[float]] = []  # per axis [p_pos, p_cross, p_vel]
        self._to_predict = 0  # loops until the next prediction (nextPredictionMs)
        self.reset()

    def reset(self) -> None:
        """Back to the initial variances (estimatorKalmanInit), as after kalman.resetEstimation."""
        std = (INITIAL_STD_POS_XY, INITIAL_STD_POS_XY, INITIAL_STD_POS_Z)
        self.p = [[s * s, 0.0, INITIAL_STD_VEL * INITIAL_STD_VEL] for s in std]
        self._to_predict = 0  # estimatorKalmanInit: the next loop predicts
        self._finalize()

    def advance(self, dt: float) -> None:
        """Let ``dt`` seconds of the estimator task pass, loop by 1 ms loop: a prediction when due, then noise."""
        for _ in range(max(0, int(round(dt / LOOP_DT)))):
            if self._to_predict <= 0:
                self._to_predict = PREDICT_LOOPS
                for p in self.p:  # A = [[1, dt], [0, 1]]: P <- A P A'
                    pp, pv, vv = p
                    p[0] = pp + 2.0 * PREDICT_DT * pv + PREDICT_DT * PREDICT_DT * vv
                    p[1] = pv + PREDICT_DT * vv
            self._to_predict -= 1
            for axis, p in enumerate(self.p):
                q = PROC_NOISE_ACC[axis] * LOOP_DT
                p[0] += (q * LOOP_DT) ** 2
                p[2] += q * q
            self._finalize()

    def update_position(self, std: float = EXT_POS_STD) -> None:
        """One external position measurement on every axis (H = [1, 0], R = std^2), Joseph form."""
        r = std * std
        for p in self.p:
            pp, pv, vv = p
            s = pp + r
            k0, k1 = pp / s, pv / s
            # (I - K H) P (I - K H)' + K R K'
            p[0] = (1.0 - k0) ** 2 * pp + k0 * k0 * r
            p[1] = (1.0 - k0) * (pv - k1 * pp) + k0 * k1 * r
            p[2] = vv - 2.0 * k1 * pv + k1 * k1 * pp + k1 * k1 * r
        self._finalize()

    def _finalize(self) -> None:
        for p in self.p:
            p[0] = min(max(p[0], MIN_COVARIANCE), MAX_COVARIANCE)
            p[2] = min(max(p[2], MIN_COVARIANCE), MAX_COVARIANCE)
            p[1] = min(p[1], MAX_COVARIANCE)  # off the diagonal only the upper bound, as kalmanCoreFinalize

    def var_pos(self, axis: int) -> float:
        """kalman.varX / varY / varZ (m^2)."""
        return self.p[axis][0]

    def var_vel(self, axis: int) -> float:
        """kalman.varPX / varPY / varPZ ((m/s)^2)."""
        return self.p[axis][2]
