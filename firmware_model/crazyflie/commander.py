"""The commander and its watchdog: which setpoint the controller sees at each tick.

Layout of a setpoint array (``SP_*``): position, velocity and acceleration in the
z-up lab frame (m, m/s, m/s^2), yaw (rad), the time it was received (s), and the
mode the supervisor gives it. Velocity/acceleration are feedforward; a
controller that has none (pid) never reads them.

Watchdog, as crazyflie-firmware src/modules/src/supervisor.c:
COMMANDER_WDT_TIMEOUT_STABILIZE = 500 ms -> "warning, level out"
(supervisorOverrideSetpoint: x/y disabled, roll = pitch = 0, yaw rate 0, z kept,
the last velocity/acceleration feedforward kept with it);
COMMANDER_WDT_TIMEOUT_SHUTDOWN = 2000 ms -> the null setpoint, motors stop and
the vehicle disarms (it needs a new arm command, as the supervisor's
exception state). The firmware compares with ">": a setpoint exactly 500 ms old
still flies.
"""

from __future__ import annotations

from firmware_model.crazyflie.compiled import cached_kernel

SP_X, SP_Y, SP_Z, SP_VX, SP_VY, SP_VZ, SP_AX, SP_AY, SP_AZ, SP_YAW, SP_STAMP, SP_MODE = range(12)
SP_SIZE = 12

MODE_POSITION = 0.0  # normal flight on a position setpoint
MODE_LEVEL = 1.0  # watchdog warning: level out, hold z
MODE_STOP = 2.0  # null setpoint: motors off

WDT_LEVEL_S = 0.5  # COMMANDER_WDT_TIMEOUT_STABILIZE, supervisor.c
WDT_SHUTDOWN_S = 2.0  # COMMANDER_WDT_TIMEOUT_SHUTDOWN, supervisor.c

# Kernel bookkeeping array (``K_*``), shared by commander, estimate and kernel.
# K_VBAT: batteryCompensation's low-passed supply voltage (V).
K_TICK, K_ARMED, K_HAVE_SP, K_USE_EXT, K_EREAD, K_EHEAD, K_EUNREAD, K_VBAT, K_SIZE = 0, 1, 2, 3, 4, 5, 6, 7, 8


@cached_kernel
def effective_setpoint(t, sp, k, spe):
    """Fill ``spe`` with the setpoint the controller sees at time ``t`` (s); may disarm via ``k``."""
    for i in range(SP_SIZE):
        spe[i] = sp[i]
    if k[K_ARMED] == 0.0 or k[K_HAVE_SP] == 0.0:
        spe[SP_MODE] = MODE_STOP
        return
    age = t - sp[SP_STAMP]
    if age > WDT_SHUTDOWN_S + 1e-9:
        spe[SP_MODE] = MODE_STOP
        k[K_ARMED] = 0.0
        k[K_HAVE_SP] = 0.0
    elif age > WDT_LEVEL_S + 1e-9:
        # supervisorOverrideSetpoint keeps the last velocity/acceleration: "Keep Z as it is".
        spe[SP_MODE] = MODE_LEVEL
    else:
        spe[SP_MODE] = MODE_POSITION
