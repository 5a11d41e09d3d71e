"""Compile the real crazyflie-firmware controllers, mixer and motor chain into a shared library (development tool).

Nothing of the firmware is stored in this repository: given a checkout, this
module writes a generated harness and a Kconfig-style ``autoconf.h`` into a
temporary directory and compiles, from the checkout itself,

- controller_pid.c, position_controller_pid.c, attitude_pid_controller.c, pid.c, filter.c, num.c,
  controller_mellinger.c, controller_lee.c (with ``-DUNIT_TEST_MODE``, which turns the
  firmware's own PARAM_*/LOG_* macros into no-ops, as its Python bindings do);
- power_distribution_quadrotor.c (powerDistribution, powerDistributionCap);
- the motor chain, which in the firmware sits in hardware files: ``batteryCompensation``
  (static, stabilizer.c) and ``motorsCompensateBatteryVoltage`` / ``motorsConv16ToBits``
  (motors.c) are cut out of the checkout's sources by name at build time and compiled
  unchanged, except that the function-static filtered supply voltage of
  ``batteryCompensation`` is hoisted to file scope (same initialiser) so a harness can
  restart it, and ``pmGetBatteryVoltage`` is the harness's settable battery.

Two source layouts are known (``sources``): 2026.08's (controllers under
src/modules/src/controller/, pid.c in src/utils) and 2023.02's (all in
src/modules/src, pid.c there too; no controller_lee.c, no platform thrust
constants, an unfiltered ``batteryCompensation`` and a ``motorsCompensateBatteryVoltage``
that asks ``motorMap[id]->drvType == BRUSHED``: cut out as above, with that test
replaced by true, the CF2's motors being brushed).

The harness (``HARNESS_C``) turns the project's flat arrays (setpoint, estimate: see
firmware_model/crazyflie/commander.py, estimate.py) into the firmware's structs the way
the firmware fills them (kalman_core.c attitude from the quaternion, pitch inverted;
gyro in deg/s; supervisorOverrideSetpoint for level-out; the null setpoint for stop).
"""

from __future__ import annotations

import ctypes
import re
import subprocess
import tempfile
from pathlib import Path

BUILDS = {  # Kconfig choice "Crazyflie 2.X platform setup" (Kconfig; default CRAZYFLIE_21_PLUS)
    "cf2.1+": "CONFIG_CRAZYFLIE_21_PLUS",
    "legacy": "CONFIG_CRAZYFLIE_LEGACY_PROPELLERS",
}

SOURCES = (
    "src/modules/src/controller/controller_pid.c",
    "src/modules/src/controller/position_controller_pid.c",
    "src/modules/src/controller/attitude_pid_controller.c",
    "src/modules/src/controller/controller_mellinger.c",
    "src/modules/src/controller/controller_lee.c",
    "src/utils/src/pid.c",
    "src/utils/src/filter.c",
    "src/utils/src/num.c",
    "src/modules/src/power_distribution_quadrotor.c",
)
# The 2023 layout (tag 2023.02): the same concepts, before the controller/ folder and controller_lee.c.
SOURCES_2023 = (
    "src/modules/src/controller_pid.c",
    "src/modules/src/position_controller_pid.c",
    "src/modules/src/attitude_pid_controller.c",
    "src/modules/src/controller_mellinger.c",
    "src/modules/src/pid.c",
    "src/utils/src/filter.c",
    "src/utils/src/num.c",
    "src/modules/src/power_distribution_quadrotor.c",
)


def sources(fw: Path) -> tuple[str, ...]:
    """Return the controller and mixer sources of checkout ``fw`` (its layout: 2026.08's or 2023.02's)."""
    return SOURCES if (fw / SOURCES[0]).exists() else SOURCES_2023


def has_lee(fw: Path) -> bool:
    """Return True if checkout ``fw`` has controller_lee (absent from 2023.02)."""
    return any(s.endswith("controller_lee.c") for s in sources(fw))

INCLUDES = (
    "src/modules/interface", "src/modules/interface/controller", "src/hal/interface", "src/utils/interface",
    "src/utils/interface/lighthouse", "src/config", "src/drivers/interface", "src/platform/interface",
)

HARNESS_C = r"""
#include <string.h>
#include <math.h>
#include "stabilizer_types.h"
#include "controller_pid.h"
#include "controller_mellinger.h"
#ifdef HAVE_LEE
#include "controller_lee.h"
#endif
#include "power_distribution.h"
#include "platform_defaults.h"
#if __has_include("physicalConstants.h")
#include "physicalConstants.h"
#endif
#ifndef THRUST_MAX /* 2023.02: no platform thrust constants; h_const reports them as NaN */
#define THRUST_MAX NAN
#define THRUST_MIN NAN
#define THRUST2TORQUE NAN
#define VMOTOR2THRUST0 NAN
#define VMOTOR2THRUST1 NAN
#define VMOTOR2THRUST2 NAN
#define VMOTOR2THRUST3 NAN
#endif
#ifndef ARM_LENGTH
#define ARM_LENGTH NAN
#endif

static controllerMellinger_t mel;
#ifdef HAVE_LEE
static controllerLee_t lee;
#endif
static control_t ctl;
float h_battery = 3.7f;
float pmGetBatteryVoltage(void) { return h_battery; }
void h_chain_reset(void);
void h_battery_compensation(const motors_thrust_uncapped_t* in, motors_thrust_uncapped_t* out);
uint16_t h_conv16_to_bits(uint16_t bits);
float h_supply_voltage(void);

void h_init(int which) {
  memset(&ctl, 0, sizeof(ctl));
  if (which == 0) {
    /* controller_pid keeps its memory in file statics and attitudeControllerInit runs once; a call
       with the null setpoint at a tick where no loop runs makes the next real setpoint a mode
       change, so controllerPidReinitialize gives the state a freshly booted firmware has. */
    setpoint_t sp; state_t st; sensorData_t se;
    memset(&sp, 0, sizeof(sp)); memset(&st, 0, sizeof(st)); memset(&se, 0, sizeof(se));
#ifdef LAYOUT_2023
    /* 2023.02 has no reset on a mode change: a null setpoint at a tick where every loop runs zeroes the
       held thrust, so the PIDs reset; then pidInit gives the position PIDs fresh filters. */
    controllerPid(&ctl, &sp, &se, &st, 0);
    controllerPidInit();
#else
    controllerPidInit();
    controllerPid(&ctl, &sp, &se, &st, 1);
#endif
    memset(&ctl, 0, sizeof(ctl));
  }
  if (which == 1) controllerMellingerInit(&mel);
#ifdef HAVE_LEE
  if (which == 2) controllerLeeInit(&lee);
#endif
}

/* in: sp[12] (x y z vx vy vz ax ay az yaw_rad stamp mode) then est[13] (p v q(wxyz) w_rad/s). */
static void fill(const double* in, setpoint_t* sp, state_t* st, sensorData_t* se) {
  const double* e = in + 12;
  memset(sp, 0, sizeof(*sp)); memset(st, 0, sizeof(*st)); memset(se, 0, sizeof(*se));
  float q0 = e[6], q1 = e[7], q2 = e[8], q3 = e[9];
  st->position.x = e[0]; st->position.y = e[1]; st->position.z = e[2];
  st->velocity.x = e[3]; st->velocity.y = e[4]; st->velocity.z = e[5];
  st->attitudeQuaternion.w = q0; st->attitudeQuaternion.x = q1;
  st->attitudeQuaternion.y = q2; st->attitudeQuaternion.z = q3;
  /* kalman_core.c kalmanCoreExternalizeState */
  float yaw = atan2f(2*(q1*q2+q0*q3), q0*q0 + q1*q1 - q2*q2 - q3*q3);
  float pitch = asinf(-2*(q1*q3 - q0*q2));
  float roll = atan2f(2*(q2*q3+q0*q1), q0*q0 - q1*q1 - q2*q2 + q3*q3);
  st->attitude.roll = roll * (180.0f / (float)M_PI);
  st->attitude.pitch = -pitch * (180.0f / (float)M_PI);
  st->attitude.yaw = yaw * (180.0f / (float)M_PI);
  se->gyro.x = e[10] * (180.0 / M_PI); se->gyro.y = e[11] * (180.0 / M_PI); se->gyro.z = e[12] * (180.0 / M_PI);
  int mode = (int)in[11];
  if (mode == 2) return; /* supervisor: the null setpoint */
  sp->position.x = in[0]; sp->position.y = in[1]; sp->position.z = in[2];
  sp->velocity.x = in[3]; sp->velocity.y = in[4]; sp->velocity.z = in[5];
  sp->acceleration.x = in[6]; sp->acceleration.y = in[7]; sp->acceleration.z = in[8];
  sp->attitude.yaw = in[9] * (180.0 / M_PI);
  sp->mode.x = modeAbs; sp->mode.y = modeAbs; sp->mode.z = modeAbs; sp->mode.yaw = modeAbs;
  sp->velocity_body = false;
  if (mode == 1) { /* supervisor.c supervisorOverrideSetpoint, supervisorStateWarningLevelOut */
    sp->mode.x = modeDisable; sp->mode.y = modeDisable;
    sp->mode.roll = modeAbs; sp->mode.pitch = modeAbs; sp->mode.yaw = modeVelocity;
    sp->attitude.roll = 0; sp->attitude.pitch = 0; sp->attitudeRate.yaw = 0;
  }
}

/* out: mode thrust roll pitch yaw thrustSi torqueX torqueY torqueZ (the project's CTL_* layout). */
void h_control(int which, const double* in, unsigned int tick, double* out) {
  setpoint_t sp; state_t st; sensorData_t se;
  fill(in, &sp, &st, &se);
  if (which == 0) controllerPid(&ctl, &sp, &se, &st, tick);
  if (which == 1) controllerMellinger(&mel, &ctl, &sp, &se, &st, tick);
#ifdef HAVE_LEE
  if (which == 2) controllerLee(&lee, &ctl, &sp, &se, &st, tick);
#endif
  for (int i = 0; i < 9; i++) out[i] = 0.0;
  out[0] = ctl.controlMode == controlModeForceTorque ? 1.0 : 0.0;
  if (ctl.controlMode == controlModeForceTorque) {
    out[5] = ctl.thrustSi; out[6] = ctl.torqueX; out[7] = ctl.torqueY; out[8] = ctl.torqueZ;
  } else {
    out[1] = ctl.thrust; out[2] = ctl.roll; out[3] = ctl.pitch; out[4] = ctl.yaw;
  }
}

/* stabilizer.c controlMotors, then motorsSetRatio's 16 -> 8 bit conversion.
   ctl_in: the CTL_* layout; out: uncapped[4] batcomp[4] pwm16[4] bits[4] capped supplyVoltage. */
void h_motors(const double* c, double battery, double* out) {
  control_t k; memset(&k, 0, sizeof(k));
  if (c[0] == 1.0) {
    k.controlMode = controlModeForceTorque;
    k.thrustSi = c[5]; k.torqueX = c[6]; k.torqueY = c[7]; k.torqueZ = c[8];
  } else {
    k.controlMode = controlModeLegacy;
    k.thrust = c[1]; k.roll = (int16_t)c[2]; k.pitch = (int16_t)c[3]; k.yaw = (int16_t)c[4];
  }
  motors_thrust_uncapped_t unc, comp; motors_thrust_pwm_t pwm;
  h_battery = battery;
  powerDistribution(&k, &unc);
  h_battery_compensation(&unc, &comp);
#ifdef CAP_RETURNS_VOID /* 2023.02: powerDistributionCap returns nothing; the flag is recomputed */
  powerDistributionCap(&comp, &pwm);
  bool capped = false;
  for (int i = 0; i < 4; i++) capped = capped || comp.list[i] > UINT16_MAX;
#else
  bool capped = powerDistributionCap(&comp, &pwm);
#endif
  for (int i = 0; i < 4; i++) {
    out[i] = unc.list[i]; out[4 + i] = comp.list[i]; out[8 + i] = pwm.list[i];
    out[12 + i] = h_conv16_to_bits(pwm.list[i]);
  }
  out[16] = capped; out[17] = h_supply_voltage();
}

double h_const(int i) {
  const double v[] = {THRUST_MAX, THRUST_MIN, THRUST2TORQUE, VMOTOR2THRUST0, VMOTOR2THRUST1,
                      VMOTOR2THRUST2, VMOTOR2THRUST3, CF_MASS, ARM_LENGTH};
  return v[i];
}
"""

CONST_NAMES = ("THRUST_MAX", "THRUST_MIN", "THRUST2TORQUE", "VMOTOR2THRUST0", "VMOTOR2THRUST1",
               "VMOTOR2THRUST2", "VMOTOR2THRUST3", "CF_MASS", "ARM_LENGTH")


def extract_function(text: str, name: str) -> str:
    """Return the C definition of function ``name`` (signature through its closing brace) from ``text``."""
    m = re.search(r"^[A-Za-z_][\w \*]*\b" + re.escape(name) + r"\s*\([^;{]*\)\s*\{", text, re.M)
    if m is None:
        raise ValueError(f"function {name} not found")
    depth, i = 0, m.end() - 1
    while True:
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        if depth == 0:
            return text[m.start():i + 1]
        i += 1


def chain_source(fw: Path) -> str:
    """Return the translation unit of the motor chain, cut from stabilizer.c and motors.c of checkout ``fw``."""
    stab = (fw / "src/modules/src/stabilizer.c").read_text()
    motors = (fw / "src/drivers/src/motors.c").read_text()
    motors_h = (fw / "src/drivers/interface/motors.h").read_text()
    bits = re.search(r"#define MOTORS_PWM_BITS\s+(\d+)", motors_h).group(1)
    comp = extract_function(stab, "batteryCompensation")
    init = re.search(r"static float supplyVoltage = ([^;]+);", comp)
    if init is not None:
        comp = comp.replace(init.group(0), "")
        start, supply = init.group(1), "supplyVoltage"
    else:  # 2023.02: no filter, the battery as read
        start, supply = "4.2f", "pmGetBatteryVoltage()"
    compensate = extract_function(motors, "motorsCompensateBatteryVoltage").replace(
        "motorMap[id]->drvType == BRUSHED", "1")
    body = "\n\n".join([
        "#include <math.h>\n#include <stdint.h>\n#include <stdbool.h>\n#include \"autoconf.h\"",
        "#include \"stabilizer_types.h\"\n#include \"platform_defaults.h\"",
        "#define ASSERT(e)\n#define STABILIZER_NR_OF_MOTORS 4",
        f"#define MOTORS_PWM_BITS {bits}",
        "float pmGetBatteryVoltage(void);",
        f"static float supplyVoltage = {start};",
        compensate,
        extract_function(motors, "motorsConv16ToBits"),
        comp,
        f"void h_chain_reset(void) {{ supplyVoltage = {start}; }}",
        f"float h_supply_voltage(void) {{ return {supply}; }}",
        "void h_set_supply(double v) { supplyVoltage = v; }",
        "void h_battery_compensation(const motors_thrust_uncapped_t* a, motors_thrust_uncapped_t* b)"
        " { batteryCompensation(a, b); }",
        "uint16_t h_conv16_to_bits(uint16_t b) { return motorsConv16ToBits(b); }",
    ])
    return body


def build(fw: Path, variant: str, workdir: Path) -> Path:
    """Compile the library for build ``variant`` (a BUILDS key) of checkout ``fw`` in ``workdir``; return its path."""
    gen = workdir / "generated"
    gen.mkdir(parents=True, exist_ok=True)
    # The firmware's default cf2 configuration (configs/cf2_defconfig + Kconfig defaults).
    (gen / "autoconf.h").write_text("\n".join([
        "#define CONFIG_PLATFORM_CF2 1", "#define CONFIG_ENABLE_THRUST_BAT_COMPENSATED 1",
        f"#define {BUILDS[variant]} 1", ""]))
    (workdir / "harness.c").write_text(HARNESS_C)
    (workdir / "chain.c").write_text(chain_source(fw))
    lib = workdir / f"libcf_{variant.replace('.', '').replace('+', 'plus')}.so"
    incs = [f"-I{gen}"] + [f"-I{fw / d}" for d in INCLUDES]
    srcs = [str(fw / s) for s in sources(fw)] + [str(workdir / "harness.c"), str(workdir / "chain.c")]
    power = (fw / "src/modules/src/power_distribution_quadrotor.c").read_text()
    defs = (["-DHAVE_LEE"] if has_lee(fw) else ["-DLAYOUT_2023"]) + (
        ["-DCAP_RETURNS_VOID"] if re.search(r"^void powerDistributionCap\(", power, re.M) else [])
    cmd = ["gcc", "-shared", "-fPIC", "-O2", "-ffp-contract=off", "-fno-strict-aliasing", "-DUNIT_TEST_MODE",
           "-w", *defs, *incs, *srcs, "-lm", "-o", str(lib)]
    subprocess.run(cmd, check=True)
    return lib


class Firmware:
    """The compiled firmware of one build, driven through ctypes."""

    def __init__(self, fw: Path, variant: str = "cf2.1+", workdir: Path | None = None) -> None:
        self.variant = variant
        self._tmp = None if workdir is not None else tempfile.TemporaryDirectory(prefix="cf_golden_")
        wd = workdir if workdir is not None else Path(self._tmp.name)
        self.lib = ctypes.CDLL(str(build(fw, variant, wd)))
        dp = ctypes.POINTER(ctypes.c_double)
        self.lib.h_control.argtypes = (ctypes.c_int, dp, ctypes.c_uint, dp)
        self.lib.h_motors.argtypes = (dp, ctypes.c_double, dp)
        self.lib.h_const.restype = ctypes.c_double
        self.lib.h_init.argtypes = (ctypes.c_int,)
        self.lib.h_set_supply.argtypes = (ctypes.c_double,)
        self._in = (ctypes.c_double * 25)()
        self._out = (ctypes.c_double * 18)()

    def constants(self) -> dict[str, float]:
        """Return the build's platform constants (platform_defaults_cf2.h) by name."""
        return {n: float(self.lib.h_const(i)) for i, n in enumerate(CONST_NAMES)}

    def init(self, which: int) -> None:
        """Init controller ``which`` (0 pid, 1 mellinger, 2 lee) and the motor chain's voltage filter."""
        self.lib.h_init(which)
        self.lib.h_chain_reset()

    def control(self, which: int, sp, est, tick: int) -> list[float]:
        """Return control_t (CTL_* layout, 9 numbers) for setpoint ``sp`` (12) and estimate ``est`` (13)."""
        for i in range(12):
            self._in[i] = sp[i]
        for i in range(13):
            self._in[12 + i] = est[i]
        self.lib.h_control(which, self._in, tick, self._out)
        return list(self._out[:9])

    def motors(self, ctl, battery: float) -> list[float]:
        """Run the motor chain on ``ctl`` at battery ``battery`` V; 18 numbers (see HARNESS_C h_motors)."""
        c = (ctypes.c_double * 9)(*ctl)
        self.lib.h_motors(c, battery, self._out)
        return list(self._out[:18])
