"""The firmware's parameter and log names for what the model has, bound to a ``CrtpVehicle``.

Parameter groups and names, types and flags are crazyflie-firmware's. The controller gains' rows
come from each controller's ``FIRMWARE`` declaration (firmware_model.crazyflie.controllers), in the
registry's order (pid, mellinger, lee); the rest follow stabilizer.c, commander.c,
crtp_commander_high_level.c, supervisor.c, estimator_kalman.c, motors.c, led.c, the deck drivers and
version.vtpl. Where the model has
one gain for two firmware axes both names reach that one gain: writing either sets both.
``stabilizer.controller`` takes the firmware's ControllerType (controller.h): 0 AutoSelect (the
pid, as the firmware's default), 1 PID, 2 Mellinger, 3 INDI, 4 Brescianini, 5 Lee; INDI and
Brescianini are not modelled, so a write of 3 or 4 leaves the controller as it was (the reply
carries the value in force). ``stabilizer.estimator`` (estimator.h StateEstimatorType) reads 2, Kalman:
the estimate model stands for the Kalman filter fed by external position, as a mocap lab flies it;
a write of anything else leaves it and says so on the console. The ``kalman`` log group carries that
estimate (stateX..Z, statePX..PZ in the body frame) and the filter's variances
(firmware_model.crtp.kalman_covariance), which ``kalman.resetEstimation`` resets. ``motor.m1..m4``
are the four motor commands after battery compensation and the cap, as motorsSetRatio stores them.
``controller.*`` is controller_pid.c's group (control_t, gyro, accelz, actuatorThrust, attitude and rate
desired), refreshed while pid flies; like the firmware's statics it keeps its last values otherwise.
The ``deck.bc*`` flags read 1 for the decks the profile declares (firmware_model.crazyflie.decks: flow2,
zranger2), 0 for the rest, and ``range.zrange``, ``motion.deltaX``/``deltaY`` carry their measurements
(0 without them, as the firmware's drivers, compiled in, log 0 with no deck). ``ring.effect``
(persistent, default 6: CONFIG_DECK_LEDRING_DEFAULT_EFFECT) and ``led.bitmask`` hold what is written
and drive nothing: no LED ring or LED is modelled.
``posCtl.*`` is position_controller_pid.c's group as far as cfclient's PID-tuning log configs and the
firmware's state go: the position and velocity PIDs' desired values (x, y and vx, vy body-yaw-aligned)
and the estimate in the yaw frame, kept by the pid kernel at 100 Hz (firmware_model.crazyflie.controllers.pid
S_DES_*, S_BODY_*); the PID terms' outputs (Xp, Xi, ...) are not served. ``gyro.x..z`` (stabilizer.c) is
the rate the controller reads (deg/s). ``imu_sensors`` is sensors_bmi088_bmp3xx.c's group (the
Crazyflie 2.1's sensors): BMP3XX reads 0, the model has no barometer; the IMU's mounting angles
imuPhi/imuTheta/imuPsi read 0 and a write of anything else is refused on the console (the model's
IMU is the body frame). ``firmware.revision0/revision1`` carry the crazyflie-firmware commit the
emulator follows (version.vtpl: its first 8 and next 4 hex digits), ``modified`` 1: it is a model.
``system.taskDump`` (firmware_model.crtp.sysload) and ``health.*`` (firmware_model.crtp.health) run
what the firmware runs for them, on the emulator.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, Sequence

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.decks import DeckSensors
from firmware_model.crazyflie.gains import FirmwareParam, ParamType
from firmware_model.crtp import log as L
from firmware_model.crtp import param as P
from firmware_model.crtp.health import HealthTest
from firmware_model.crtp.high_level import HighLevelCommander
from firmware_model.crtp.kalman_covariance import KalmanCovariance
from firmware_model.crtp.param import ParamSpec
from firmware_model.crtp.supervisor import Supervisor
from firmware_model.crtp.sysload import TaskDump


class CrtpVehicle(Protocol):
    """What the names bind to: the part of ``firmware_model.crtp.vehicle.CrtpVehicle`` a parameter or log reads."""

    supervisor: Supervisor
    high_level: HighLevelCommander
    en_high_level: int
    log_state: Any  # the latest state the log variables read
    covariance: KalmanCovariance
    decks: DeckSensors
    ring_effect: int
    led_bitmask: int
    health: HealthTest
    task_dump: TaskDump
    params: P.ParamService  # the served parameters (system.storageStats counts their stored values)

    def say(self, text: str) -> None:
        """Queue a console line (CRTP port 0), as the firmware's DEBUG_PRINT."""

    def set_imu_angle(self, name: str, value: float) -> None:
        """Refuse a mounting angle other than 0 (the model's IMU is the body frame)."""

    def controller_type(self) -> float:
        """Return the firmware's ControllerType in force."""

    def set_controller_type(self, value: float) -> None:
        """Switch the controller as a write of ``stabilizer.controller`` does."""

    def gain(self, controller: str, gain: str) -> float:
        """Return the emulated ``gain`` of ``controller``."""

    def set_gain(self, controller: str, gain: str, value: float) -> None:
        """Set the emulated ``gain`` of ``controller``."""

    def estimator_type(self) -> float:
        """Return the firmware's StateEstimatorType in force."""

    def set_estimator_type(self, value: float) -> None:
        """Switch the estimator as a write of ``stabilizer.estimator`` does."""

    def reset_estimation(self, value: float) -> None:
        """Reset the estimator as a write of ``kalman.resetEstimation`` does."""

CONTROLLER_TYPES = {0: "pid", 1: "pid", 2: "mellinger", 5: "lee"}  # ControllerType -> model controller
# controller_pid.c LOG_GROUP_START(controller), in order
PID_LOG = ("cmd_thrust", "cmd_roll", "cmd_pitch", "cmd_yaw", "r_roll", "r_pitch", "r_yaw", "accelz", "actuatorThrust",
           "roll", "pitch", "yaw", "rollRate", "pitchRate", "yawRate")
ESTIMATOR_KALMAN = 2  # StateEstimatorTypeKalman, the one estimator the emulator has
LEDRING_DEFAULT_EFFECT = 6  # CONFIG_DECK_LEDRING_DEFAULT_EFFECT (src/deck/drivers/src/Kconfig)
# deck.bc*: the flags of the usual decks (deck drivers' PARAM_ADD_CORE(PARAM_UINT8 | PARAM_RONLY, bc...))
# (bcDWM1000: locodeck.c's older name of bcLoco, still declared; cfclient's FlightTab reads it)
DECK_FLAGS = ("bcAI", "bcActiveMarker", "bcBuzzer", "bcDWM1000", "bcFlow", "bcFlow2", "bcLedRing", "bcLighthouse4",
              "bcLoco", "bcMultiranger", "bcUSD", "bcZRanger", "bcZRanger2")
CONTROLLER_IDS = {"pid": 1, "mellinger": 2, "lee": 5}
# the crazyflie-firmware commit whose sources the emulator follows, 2a18fc299d7b...: version.vtpl's V_REVISION_0
# (hex digits 0-7) and V_REVISION_1 (8-11), as tools/make/versionTemplate.py cuts them
FIRMWARE_REVISION0, FIRMWARE_REVISION1 = 0x2A18FC29, 0x9D7B
# position_controller_pid.c LOG_GROUP_START(posCtl), the part served (controllers.pid S_DES_X..S_BODY_VY order)
POS_CTL_LOG = ("targetX", "targetY", "targetZ", "targetVX", "targetVY", "targetVZ", "bodyX", "bodyY", "bodyVX",
               "bodyVY")
IMU_ANGLES = ("imuPhi", "imuTheta", "imuPsi")  # sensors_bmi088_bmp3xx.c, deg

_CTYPES = {ParamType.FLOAT: P.FLOAT, ParamType.UINT16: P.UINT16}


def _gain(v: CrtpVehicle, controller: str, fw: FirmwareParam) -> ParamSpec:
    return ParamSpec(fw.group, fw.short_name, _CTYPES[fw.ctype], lambda: v.gain(controller, fw.gain),
                     lambda x: v.set_gain(controller, fw.gain, x), core=fw.core, persistent=fw.persistent)


def param_specs(v: CrtpVehicle) -> list[ParamSpec]:
    """Return every parameter of the emulated firmware, in TOC order."""
    specs = [_gain(v, name, fw) for name, spec in CONTROLLERS.items() for fw in spec.firmware]
    sup = v.supervisor
    hl = v.high_level
    specs += [
        ParamSpec("stabilizer", "controller", P.UINT8, v.controller_type, v.set_controller_type, core=True),
        ParamSpec("stabilizer", "stop", P.UINT8, lambda: sup.param_stop,
                  lambda x: setattr(sup, "param_stop", int(x)), core=True),
        ParamSpec("commander", "enHighLevel", P.UINT8, lambda: v.en_high_level,
                  lambda x: setattr(v, "en_high_level", int(x)), core=True),
        ParamSpec("hlCommander", "groupmask", P.UINT8, lambda: hl.group_mask,
                  lambda x: setattr(hl, "group_mask", int(x)), core=True),
        ParamSpec("supervisor", "prefltTimeout", P.UINT16, lambda: sup.preflight_timeout_s * 1000.0,
                  lambda x: setattr(sup, "preflight_timeout_s", x / 1000.0), persistent=True),
        ParamSpec("supervisor", "landedTimeout", P.UINT16, lambda: sup.landed_timeout_s * 1000.0,
                  lambda x: setattr(sup, "landed_timeout_s", x / 1000.0), persistent=True),
        ParamSpec("stabilizer", "estimator", P.UINT8, v.estimator_type, v.set_estimator_type, core=True),
        # estimator_kalman.c: the estimator clears it once it has reset (the next loop), so it reads 0
        ParamSpec("kalman", "resetEstimation", P.UINT8, lambda: 0, v.reset_estimation, core=True),
        ParamSpec("ring", "effect", P.UINT8, lambda: v.ring_effect, lambda x: setattr(v, "ring_effect", int(x)),
                  core=True, persistent=True),
        ParamSpec("led", "bitmask", P.UINT8, lambda: v.led_bitmask, lambda x: setattr(v, "led_bitmask", int(x))),
        ParamSpec("firmware", "revision0", P.UINT32, lambda: FIRMWARE_REVISION0, None, core=True),
        ParamSpec("firmware", "revision1", P.UINT16, lambda: FIRMWARE_REVISION1, None, core=True),
        ParamSpec("firmware", "modified", P.UINT8, lambda: 1, None, core=True),
    ]
    specs += [ParamSpec("deck", name, P.UINT8, (lambda n: lambda: v.decks.flag(n))(name), None, core=True)
              for name in DECK_FLAGS]
    specs += [ParamSpec("imu_sensors", "BMP3XX", P.UINT8, lambda: 0, None)]
    specs += [ParamSpec("imu_sensors", name, P.FLOAT, lambda: 0.0, (lambda n: lambda x: v.set_imu_angle(n, x))(name),
                        persistent=True) for name in IMU_ANGLES]
    return specs + _service_specs(v)


def _service_specs(v: CrtpVehicle) -> list[ParamSpec]:
    """Return system.taskDump (sysload.c), system.assertInfo (system.c), system.storageStats (storage.c) and
    health.c's parameters."""
    h, dump = v.health, v.task_dump

    def bound(name: str, cast: Callable[[float], float]) -> tuple[Callable[[], float], Callable[[float], None]]:
        return lambda: getattr(h, name), lambda x: setattr(h, name, cast(x))

    def on_write(say: Callable[[], str]) -> Callable[[float], None]:
        # the firmware prints once on a non-zero write and clears the flag: the variable reads 0 again
        return lambda x: v.say(say()) if int(x) else None

    return [
        ParamSpec("system", "taskDump", P.UINT8, lambda: dump.trigger, lambda x: setattr(dump, "trigger", int(x)),
                  core=True),
        # system.c / cfassert.c printAssertSnapshotData: the emulator never asserts, so what a fresh one says
        ParamSpec("system", "assertInfo", P.UINT8, lambda: 0, on_write(lambda: "No assert information found")),
        # storage.c storagePrintStats, for the in-memory store of the persistent parameters (no EEPROM sizes)
        ParamSpec("system", "storageStats", P.UINT8, lambda: 0,
                  on_write(lambda: f"Used storage: {len(v.params.stored)} item stored "
                                   "(emulator: kept in memory, no EEPROM)")),
        ParamSpec("health", "startPropTest", P.UINT8, *bound("start_prop", int), core=True),
        ParamSpec("health", "startBatTest", P.UINT8, *bound("start_bat", int), core=True),
        ParamSpec("health", "propTestThreshold", P.FLOAT, *bound("threshold", float), core=True, persistent=True),
        ParamSpec("health", "propTestThresholdL", P.FLOAT, *bound("threshold_low", float), core=True,
                  persistent=True),
        ParamSpec("health", "propTestPWMRatio", P.UINT16, *bound("prop_pwm", int), core=True, persistent=True),
        ParamSpec("health", "batTestPWMRatio", P.UINT16, *bound("bat_pwm", int), core=True, persistent=True),
    ]


def _item(values: Callable[[], Sequence[float]], i: int) -> Callable[[], float]:
    """Return a getter of ``values()[i]``, read at every log tick."""
    return lambda: values()[i]


def log_vars(v: CrtpVehicle) -> list[L.LogVar]:
    """Return every log variable of the emulated firmware, in TOC order."""
    e = v.log_state
    out = [L.LogVar("stateEstimate", n, L.FLOAT, _item(lambda: e.est, i), core=True)
           for i, n in enumerate(("x", "y", "z", "vx", "vy", "vz"))]
    out += [L.LogVar("stateEstimate", n, L.FLOAT, _item(lambda: e.att, i), core=True)
            for i, n in enumerate(("roll", "pitch", "yaw"))]
    out += [L.LogVar("stabilizer", n, L.FLOAT, _item(lambda: e.att, i)) for i, n in enumerate(("roll", "pitch", "yaw"))]
    out += [L.LogVar("stabilizer", "thrust", L.FLOAT, lambda: e.thrust)]
    out += [L.LogVar("ctrltarget", n, L.FLOAT, _item(lambda: e.target, i), core=True) for i, n in enumerate("xyz")]
    out += [L.LogVar("pm", "vbat", L.FLOAT, lambda: e.vbat, core=True),
            L.LogVar("pm", "state", L.INT8, lambda: e.pm_state, core=True),
            L.LogVar("supervisor", "info", L.UINT16, lambda: e.info),
            L.LogVar("sys", "canfly", L.UINT8, lambda: (e.info >> 3) & 1, core=True),
            L.LogVar("sys", "isFlying", L.UINT8, lambda: (e.info >> 4) & 1, core=True),
            L.LogVar("sys", "isTumbled", L.UINT8, lambda: (e.info >> 5) & 1, core=True)]
    out += [L.LogVar("locSrv", n, L.FLOAT, _item(lambda: e.loc, i), core=True)
            for i, n in enumerate(("x", "y", "z", "qx", "qy", "qz", "qw"))]
    out += [L.LogVar("motor", f"m{i + 1}", L.UINT16, _item(lambda: e.motor, i), core=True) for i in range(4)]
    out += [L.LogVar("kalman", f"state{n}", L.FLOAT, _item(lambda: e.est, i)) for i, n in enumerate("XYZ")]
    out += [L.LogVar("kalman", f"stateP{n}", L.FLOAT, _item(lambda: e.body_vel, i)) for i, n in enumerate("XYZ")]
    out += [L.LogVar("controller", n, L.FLOAT, _item(lambda: e.pid, i)) for i, n in enumerate(PID_LOG)]
    d = v.decks
    out += [L.LogVar("range", "zrange", L.UINT16, lambda: d.zrange, core=True),
            L.LogVar("motion", "deltaX", L.INT16, lambda: d.delta_x),
            L.LogVar("motion", "deltaY", L.INT16, lambda: d.delta_y)]
    cov = v.covariance
    out += [L.LogVar("kalman", f"var{n}", L.FLOAT, (lambda a: lambda: cov.var_pos(a))(i)) for i, n in enumerate("XYZ")]
    out += [L.LogVar("kalman", f"varP{n}", L.FLOAT, (lambda a: lambda: cov.var_vel(a))(i))
            for i, n in enumerate("XYZ")]
    out += [L.LogVar("posCtl", n, L.FLOAT, _item(lambda: e.pos_ctl, i)) for i, n in enumerate(POS_CTL_LOG)]
    out += [L.LogVar("gyro", n, L.FLOAT, _item(lambda: e.gyro, i), core=True) for i, n in enumerate("xyz")]
    return out + _health_log(v.health)


def _health_log(h: HealthTest) -> list[L.LogVar]:
    """Return health.c's log group, in its order."""
    out = []
    for m in range(4):
        out += [L.LogVar("health", f"motorVarXM{m + 1}", L.FLOAT, (lambda k: lambda: h.var_x[k])(m)),
                L.LogVar("health", f"motorVarYM{m + 1}", L.FLOAT, (lambda k: lambda: h.var_y[k])(m))]
    return out + [L.LogVar("health", "motorPass", L.UINT8, lambda: h.motor_pass, core=True),
                  L.LogVar("health", "batterySag", L.FLOAT, lambda: h.battery_sag),
                  L.LogVar("health", "batteryPass", L.UINT8, lambda: h.battery_pass, core=True),
                  L.LogVar("health", "motorTestCount", L.UINT16, lambda: h.test_count)]

