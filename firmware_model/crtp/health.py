"""The health tests (crazyflie-firmware src/modules/src/health.c) run on the emulated motors and battery.

``health.startPropTest`` spins each motor in turn, as a brushed Crazyflie 2.1 does
(motors.c brushedMotorHealthTestSettings, platform_defaults.h): first 100 ms with every motor
stopped (the accelerometer's noise floor), then per motor 50 ms at the test PWM (health.propTestPWMRatio,
0 meaning the brushed default 0xFFFF) and 950 ms off, the accelerometer sampled over the first 100 ms
of each motor's period. The firmware's "variance" is the sum of squared deviations over its 100
samples at 1 kHz (health.c variance(): sumSq - sum^2 / n, not divided by n), so the emulator, which
samples every commander tick, scales its variance by those 100 samples. Each motor is then judged
between health.propTestThresholdL and health.propTestThreshold (0: "no threshold set", as the CF2
default HEALTH_PROPELLER_TEST_THRESHOLD), motorPass gets a bit per motor that passed and bit 7
(HEALTH_MOTOR_TEST_FINISHED_BIT) when done. ``health.startBatTest`` runs all four motors for 50 ms at
health.batTestPWMRatio (0: the brushed default 40000) and compares the battery's sag with
BAT_LOADING_SAG_THRESHOLD 0.70 V (config.h).

What the emulator measures: the accelerometer is the model's specific force along the body axes (in g)
and the voltage is the battery model's (firmware_model.crtp.battery) under the test's load. The model
has no propeller imbalance and no frame vibration, so a propeller test on the emulator measures a
still frame: what a real Crazyflie reports for a motor whose propeller does not shake it. The test's
motor commands show in motor.m1..m4 and load the battery; they are not fed to the rigid-body dynamics
(one motor's 50 ms pulse on the ground). The firmware runs a test whenever it is asked, in flight
too, and stops the controller for it; the emulator refuses while the supervisor says flying.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from firmware_model.crazyflie.rotation import lab_to_body

N_SAMPLES = 100  # PROPTEST_NBR_OF_VARIANCE_VALUES, one per 1 ms loop
THRESHOLD_HIGH, THRESHOLD_LOW = 0.0, 0.01  # HEALTH_PROPELLER_TEST_THRESHOLD(_LOW), platform_defaults.h
ON_S, OFF_S, VARIANCE_START_S = 0.050, 0.950, 0.0  # HEALTH_BRUSHED_ON/OFF_PERIOD_MSEC, _VARIANCE_START_MSEC
PROP_PWM_DEFAULT, BAT_PWM_DEFAULT = 0xFFFF, 40000  # HEALTH_BRUSHED_PROP/BAT_ON_PERIOD_PWM_RATIO
BAT_SAG_THRESHOLD_V = 0.70  # BAT_LOADING_SAG_THRESHOLD, config.h
BAT_TEST_S = 0.050  # health.c: the battery test's load lasts ticks 1..50
FINISHED_BIT = 7  # HEALTH_MOTOR_TEST_FINISHED_BIT
NOISE, PROP, BAT, DONE = "measureNoiseFloor", "measureProp", "testBattery", "testDone"


def _variance(samples: list[float]) -> float:
    """Return health.c's variance of ``samples`` on its 100-sample scale (sum of squared deviations)."""
    if len(samples) < 2:
        return 0.0
    mean = sum(samples) / len(samples)
    return N_SAMPLES * sum((s - mean) ** 2 for s in samples) / len(samples)


@dataclass
class HealthTest:
    """health.c's parameters, log variables and test sequence."""

    start_prop: int = 0  # health.startPropTest: cleared when the test begins
    start_bat: int = 0  # health.startBatTest
    threshold: float = THRESHOLD_HIGH  # health.propTestThreshold
    threshold_low: float = THRESHOLD_LOW  # health.propTestThresholdL
    prop_pwm: int = 0  # health.propTestPWMRatio (0: the platform's default)
    bat_pwm: int = 0  # health.batTestPWMRatio
    var_x: list[float] = field(default_factory=lambda: [0.0] * 4)  # health.motorVarXM1..4
    var_y: list[float] = field(default_factory=lambda: [0.0] * 4)
    motor_pass: int = 0  # health.motorPass
    battery_sag: float = 0.0  # V, health.batterySag
    battery_pass: int = 0  # health.batteryPass
    test_count: int = 0  # health.motorTestCount
    state: str = DONE
    motor: int = 0  # the motor under test
    _t0: float = 0.0  # s, start of the current phase
    _acc: list[tuple[float, float, float]] = field(default_factory=list)
    _idle_v: float = 0.0
    _min_v: float = 0.0

    @property
    def running(self) -> bool:
        return self.state != DONE

    def poll(self, t: float, flying: bool, vbat: float) -> list[str]:
        """healthShallWeRunTest at ``t`` (s): start what was asked; return the console lines it prints."""
        if not (self.start_prop or self.start_bat):
            return []
        prop = bool(self.start_prop)
        self.start_prop = self.start_bat = 0
        if flying:
            return ["HEALTH: emulator: test refused while flying (the firmware would stop the controller for it)"]
        self._t0, self._acc, self._idle_v, self._min_v = t, [], vbat, vbat
        if prop:
            self.state, self.motor, self.motor_pass = NOISE, 0, 0
            return ["HEALTH: emulator: no vibration model; the accelerometer is the model's still frame"]
        self.state, self.battery_pass = BAT, 0
        return []

    def motors(self, t: float) -> tuple[float, float, float, float]:
        """Return the four motor commands (0..65535) the running test sets at ``t``."""
        cmd = [0.0] * 4
        if self.state == PROP and t - self._t0 < ON_S:
            cmd[self.motor] = float(self.prop_pwm or PROP_PWM_DEFAULT)
        elif self.state == BAT and t - self._t0 < BAT_TEST_S:
            cmd = [float(self.bat_pwm or BAT_PWM_DEFAULT)] * 4
        return cmd[0], cmd[1], cmd[2], cmd[3]

    def step(self, t: float, acc: tuple[float, float, float], vbat: float) -> list[str]:
        """One test step at ``t`` (s) with the accelerometer ``acc`` (g, body) and battery ``vbat`` (V)."""
        if self.state == NOISE:
            return self._noise_floor(t, acc)
        if self.state == PROP:
            return self._prop(t, acc, vbat)
        if self.state == BAT:
            self._min_v = min(self._min_v, vbat)
            if t - self._t0 >= BAT_TEST_S:
                return self._battery_result()
        return []

    def _noise_floor(self, t: float, acc: tuple[float, float, float]) -> list[str]:
        self._acc.append(acc)
        if t - self._t0 < N_SAMPLES * 1e-3:
            return []
        vx, vy, vz = (_variance([a[i] for a in self._acc]) for i in range(3))
        self.state, self._t0, self._acc = PROP, t, []
        return [f"HEALTH: Acc noise floor variance X+Y:{vx + vy:f}, (Z:{vz:f})"]

    def _prop(self, t: float, acc: tuple[float, float, float], vbat: float) -> list[str]:
        out = []
        since = t - self._t0
        if VARIANCE_START_S <= since < VARIANCE_START_S + N_SAMPLES * 1e-3:
            self._acc.append(acc)
            self._min_v = min(self._min_v, vbat)
        elif self._acc:
            m = self.motor
            self.var_x[m], self.var_y[m] = (_variance([a[i] for a in self._acc]) for i in range(2))
            vz = _variance([a[2] for a in self._acc])
            out.append(f"HEALTH: Motor M{m + 1} variance X+Y: {self.var_x[m] + self.var_y[m]:.2f} (Z:{vz:.2f}), "
                       f"voltage sag:{self._idle_v - self._min_v:.2f}")
            self._acc = []
        if since >= ON_S + OFF_S:
            self.motor += 1
            self._t0, self._min_v = t, self._idle_v
            if self.motor >= 4:
                out += self._prop_result()
        return out

    def _prop_result(self) -> list[str]:
        """evaluatePropResult: judge each motor, count the test, mark it finished."""
        out = []
        low, high = self.threshold_low, self.threshold
        for m in range(4):
            value = self.var_x[m] + self.var_y[m]
            if high == 0.0:
                out.append(f"HEALTH: Propeller test on M{m + 1}. No threshold set. measured: {value:0.2f}")
                continue
            ok = low <= value <= high
            out.append(f"HEALTH: Propeller test on M{m + 1} [{'PASS' if ok else 'FAIL'}]. low: {low:0.2f}, "
                       f"high: {high:0.2f}, measured: {value:0.2f}")
            if ok:
                self.motor_pass |= 1 << m
        self.test_count += 1
        self.motor_pass |= 1 << FINISHED_BIT
        self.state, self.motor = DONE, 0
        return out

    def _battery_result(self) -> list[str]:
        self.battery_sag = self._idle_v - self._min_v
        self.state = DONE
        if self.battery_sag > BAT_SAG_THRESHOLD_V:
            self.battery_pass = 0
            return [f"HEALTH: Battery sag during load test ({self.battery_sag:.2f} > {BAT_SAG_THRESHOLD_V:.2f}) "
                    "[FAILED]."]
        self.battery_pass = 1
        return [f"HEALTH: Idle:{self._idle_v:.2f}V sag: {self.battery_sag:.2f}V (< {BAT_SAG_THRESHOLD_V:.2f}V) [OK]"]


def specific_force(prev_vel, vel, quat, dt: float, g: float) -> tuple[float, float, float]:
    """Return what an ideal accelerometer reads (g, body axes): dv/dt plus gravity's reaction, in the body frame."""
    if dt <= 0.0:
        return 0.0, 0.0, 0.0
    lab = ((vel[0] - prev_vel[0]) / dt, (vel[1] - prev_vel[1]) / dt, (vel[2] - prev_vel[2]) / dt + g)
    bx, by, bz = lab_to_body(quat, lab)
    return bx / g, by / g, bz / g
