"""The compiled 1 kHz loop: commander -> estimate -> controller -> mixer -> motors -> rigid body.

One physics tick follows the firmware's stabilizer loop order (stabilizer.c:
estimator, commanderGetSetpoint + supervisorOverrideSetpoint, controller,
powerDistribution, batteryCompensation, cap, 8-bit motor PWM; mixer.py), then integrates the dynamics for 1 ms.

``control`` is a controller's compiled function, passed as a first-class
argument, so this loop knows no controller by name. These functions are not
cached themselves: numba cannot key a disk cache on a function-typed argument
across processes (it recompiles every time and its index grows stale). Each
controller module instead gets two cached entry points, ``run_ticks`` and
``run_track``, from ``bind(module)``, that call these with its own ``control``;
numba links this loop into them, so a fresh process loads one finished binary
per controller.

``arrays`` is the tuple ``(x, p, sp, spe, k, em, ebuf, ext, est, g, s, ctl, pwm,
fcmd, kf)``: state, parameters, setpoint, effective setpoint, bookkeeping, estimate
model, estimate ring buffer, external estimate, estimate, gains, controller
memory, control output, motor PWM, motor thrust commands, Kalman filter (kalman.py;
used with ``[estimate] model = "kalman"``) (see Simulator).

Every compiled function of the loop (here, and in commander, estimate,
controllers, mixer, dynamics, rotation) is built with ``_nrt=False``: no
reference counting. The loop allocates nothing (numba refuses to compile an
allocation without it) and the arrays belong to the Python caller for the
whole call. With counting on, numba wrapped each of the ~100 calls per tick
that pass arrays in atomic increments and decrements of the arrays' owners:
two thirds of a tick (pid 600 -> 200 ns; bench/bench_sim.py). The arithmetic
is the same instructions either way: the results are bit for bit the same.
"""

from __future__ import annotations

import numpy as np

from firmware_model.crazyflie.commander import (
    K_ARMED,
    K_HAVE_SP,
    K_TICK,
    K_VBAT,
    MODE_STOP,
    SP_AX,
    SP_MODE,
    SP_STAMP,
    SP_VX,
    SP_X,
    SP_YAW,
    effective_setpoint,
)
from firmware_model.crazyflie.compiled import cached_kernel, kernel
from firmware_model.crazyflie.dynamics import X_PX, X_QX, X_QY, dynamics_step
from firmware_model.crazyflie.estimate import EM_MODEL, estimate_update
from firmware_model.crazyflie.kalman import MODEL_KALMAN, kalman_update
from firmware_model.crazyflie.mixer import PWM_MEMO_VALID, motor_chain
from firmware_model.crazyflie.params import P_BAT_FILTER, P_VBAT, PWM_MAX

# Flight statistics of run_track, over the track (settling excluded), for `hil tune`'s constraints:
# ticks with a motor at the PWM cap while the motors run; the lowest/highest true position (m);
# the smallest cos(tilt) = R22 of body -> lab (1 = level).
ST_SAT_TICKS, ST_LO, ST_HI, ST_MIN_COS_TILT, ST_SIZE = 0, 1, 4, 7, 8


@kernel
def tick(control, dt, arrays):
    """Advance ``arrays`` by one physics tick of ``dt`` s under controller ``control``."""
    x, p, sp, spe, k, em, ebuf, ext, est, g, s, ctl, pwm, fcmd, kf = arrays
    i = int(k[K_TICK])
    t = i * dt
    effective_setpoint(t, sp, k, spe)
    if em[EM_MODEL] == MODEL_KALMAN:
        kalman_update(i, t, dt, x, p, em, ebuf, k, ext, est, kf, fcmd)
    else:
        estimate_update(i, t, x, em, ebuf, k, ext, est)
    control(i, spe, est, g, s, ctl)
    if spe[SP_MODE] == MODE_STOP or k[K_ARMED] == 0.0:
        for m in range(4):
            fcmd[m] = 0.0  # supervisorAreMotorsAllowedToRun() is false: motors stopped
        pwm[PWM_MEMO_VALID] = 0.0
    else:
        k[K_VBAT] += p[P_BAT_FILTER] * (p[P_VBAT] - k[K_VBAT])  # batteryCompensation's low pass (1: none)
        motor_chain(ctl, k[K_VBAT], p, pwm, fcmd)
    dynamics_step(x, p, fcmd, dt)
    k[K_TICK] = i + 1


@kernel
def run_ticks(control, n, dt, arrays):
    """Advance ``arrays`` by ``n`` physics ticks."""
    for _ in range(n):
        tick(control, dt, arrays)


@kernel
def _track_stats(x, k, fcmd, pwm, stats):
    if k[K_ARMED] != 0.0 and fcmd[0] + fcmd[1] + fcmd[2] + fcmd[3] > 0.0:
        if max(max(pwm[0], pwm[1]), max(pwm[2], pwm[3])) >= PWM_MAX:
            stats[ST_SAT_TICKS] += 1.0
    for i in range(3):
        v = x[X_PX + i]
        if v < stats[ST_LO + i]:
            stats[ST_LO + i] = v
        if v > stats[ST_HI + i]:
            stats[ST_HI + i] = v
    qx, qy = x[X_QX], x[X_QY]
    c = 1.0 - 2.0 * (qx * qx + qy * qy)
    if c < stats[ST_MIN_COS_TILT]:
        stats[ST_MIN_COS_TILT] = c


@kernel
def _apply_row(sp, k, dt, pos, vel, acc, use_ff, j):
    for i in range(3):
        sp[SP_X + i] = pos[j, i]
        sp[SP_VX + i] = vel[j, i] if use_ff else 0.0
        sp[SP_AX + i] = acc[j, i] if use_ff else 0.0
    sp[SP_STAMP] = k[K_TICK] * dt
    if k[K_ARMED] != 0.0:
        k[K_HAVE_SP] = 1.0


@kernel
def run_track(control, settle_ticks, ts, pos, vel, acc, use_ff, lat_ticks, dt, arrays, out_pos, stats):
    """Fly a whole track; return the number of ticks simulated.

    Settles ``settle_ticks`` on ``pos[0]`` (the setpoint re-sent every tick, as a
    host streaming it), then row j is sent at ``ts[j] - ts[0]`` and takes effect
    ``lat_ticks`` ticks later (the link latency), held until the next;
    ``out_pos[j]`` is the true position at the instant row j is sent.
    ``stats`` (ST_SIZE) receives the track's flight statistics (layout ``ST_*``).
    """
    x, sp, k, pwm, fcmd = arrays[0], arrays[2], arrays[4], arrays[12], arrays[13]
    for i in range(3):
        stats[ST_LO + i] = np.inf
        stats[ST_HI + i] = -np.inf
    stats[ST_SAT_TICKS] = 0.0
    stats[ST_MIN_COS_TILT] = 1.0
    n = ts.shape[0]
    ticks = 0
    for i in range(3):
        sp[SP_X + i] = pos[0, i]
        sp[SP_VX + i] = 0.0
        sp[SP_AX + i] = 0.0
    sp[SP_YAW] = 0.0
    k[K_HAVE_SP] = 1.0
    for _ in range(settle_ticks):
        sp[SP_STAMP] = k[K_TICK] * dt
        tick(control, dt, arrays)
        ticks += 1
    start = k[K_TICK]
    j_sent = 0
    j_applied = 0
    send_at = 0.0  # tick (from start) at which row j_sent is sent; row j_applied takes effect lat_ticks later
    apply_at = float(lat_ticks)
    now = 0.0
    while True:
        while j_sent < n and now >= send_at:
            for i in range(3):
                out_pos[j_sent, i] = x[X_PX + i]
            j_sent += 1
            if j_sent < n:
                send_at = np.rint((ts[j_sent] - ts[0]) / dt)
        while j_applied < n and now >= apply_at:
            _apply_row(sp, k, dt, pos, vel, acc, use_ff, j_applied)
            j_applied += 1
            if j_applied < n:
                apply_at = np.rint((ts[j_applied] - ts[0]) / dt) + lat_ticks
        if j_sent >= n and j_applied >= n:
            break
        tick(control, dt, arrays)
        _track_stats(x, k, fcmd, pwm, stats)
        ticks += 1
        now = k[K_TICK] - start
    return ticks


def bind(module):
    """Return ``(run_ticks, run_track)`` for controller ``module``: the loops above bound to its ``control``, cached.

    The wrappers close over the module, not over ``module.control``: numba
    freezes a closed-over module as a constant and resolves the attribute
    statically, whereas a closed-over (or bare global) dispatcher passed as a
    first-class value is lowered to a raw pointer, and numba refuses to cache
    the result ("uses dynamic globals"). Numba keys the cache on the closure's
    contents (the module, pickled by name); the per-controller ``__qualname__``
    also gives each controller its own index file, so first runs of two
    controllers in parallel processes cannot interleave writes to one index
    (which could map one controller's key to the other's binary).
    """

    def bound_run_ticks(n, dt, arrays):
        run_ticks(module.control, n, dt, arrays)

    def bound_run_track(settle_ticks, ts, pos, vel, acc, use_ff, lat_ticks, dt, arrays, out_pos, stats):
        return run_track(module.control, settle_ticks, ts, pos, vel, acc, use_ff, lat_ticks, dt, arrays, out_pos,
                         stats)

    for f, what in ((bound_run_ticks, "run_ticks"), (bound_run_track, "run_track")):
        f.__qualname__ = f"bind.{module.NAME}.{what}"
        f.__doc__ = f"kernel.{what} under controller {module.NAME!r}."
    return cached_kernel(bound_run_ticks), cached_kernel(bound_run_track)
