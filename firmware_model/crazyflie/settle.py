"""Settling before a replay: hover on the first setpoint until the vehicle is there and still (``settle``).

`simulate_track` starts every track from a settled hover (issue 12: after a
fixed 2 s, pid was still 12 mm low and mellinger 7 mm, a bias the scores
would carry). Settling is a pure function of the simulator's arrays and the
settle's arguments, and the trials of a campaign or of one `hil tune`
evaluation all settle on the same placement origin with the same gains; so
the settled arrays are remembered per process and copied back, bit for bit,
instead of flying the same hover again (pid settles about as many ticks as a
15 s window, mellinger several times more).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from typing import TYPE_CHECKING

import numpy as np

from firmware_model.crazyflie.dynamics import X_PX, X_VX
from firmware_model.crazyflie.estimate import EM_DROPOUT, EM_POS_NOISE, EM_VEL_NOISE

if TYPE_CHECKING:
    from firmware_model.crazyflie.simulator import Simulator

SETTLE_TOL_M = 0.0005  # m: a replay starts this close to its first setpoint (issue 12 asks <= 2 mm; mellinger's slow
# z integrator leaves a bias that costs feedforward 3.5x in z MSE at 2 mm on held postures, S9-T2)
SETTLE_SPEED = 0.005  # m/s: ... and this slow
SETTLE_MAX_S = 120.0  # s of extra settling at most (mellinger's z integrator needs ~35 s to close the last 2 mm)
_SETTLE_CHUNK = 100  # ticks between checks


_SETTLED: OrderedDict[tuple, tuple[tuple[np.ndarray, ...], int]] = OrderedDict()
_SETTLED_MAX = 32  # settled states kept per process (a tuning batch needs one per gain set)


def _key(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> tuple | None:
    """Return what a settle from ``sim``'s present state depends on, or None when it draws random numbers.

    The settle is a pure function of the simulator's arrays (state, parameters,
    gains, estimate model), its controller, link latency and the settle's
    arguments; only the estimate noise and dropout draw from numba's generator,
    whose state a copy of the arrays would not carry, so those settles are not
    reused.
    """
    em = sim._em
    if em[EM_POS_NOISE] != 0.0 or em[EM_VEL_NOISE] != 0.0 or em[EM_DROPOUT] != 0.0:
        return None
    return (sim.controller, sim._link_ticks, np.asarray(start, dtype=np.float64).tobytes(), int(min_ticks),
            float(tol).hex(), tuple((a.shape, a.tobytes()) for a in sim._arrays))


def settle(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> int:
    """Hover ``sim`` on ``start`` for ``min_ticks``, then until settled within ``tol``; return the ticks run.

    From arrays settled before (the same state, parameters, gains and
    arguments), the remembered result is copied into ``sim`` instead.
    """
    key = _key(sim, start, min_ticks, tol)
    got = _SETTLED.get(key) if key is not None else None
    if got is not None:
        _SETTLED.move_to_end(key)
        arrays, ticks = got
        for mine, settled in zip(sim._arrays, arrays):
            mine[...] = settled
        return ticks
    ticks = _fly(sim, start, min_ticks, tol)
    if key is not None:
        _SETTLED[key] = (tuple(a.copy() for a in sim._arrays), ticks)
        while len(_SETTLED) > _SETTLED_MAX:
            _SETTLED.popitem(last=False)
    return ticks


def _fly(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> int:
    ticks = 0
    limit = min_ticks + int(round(SETTLE_MAX_S / sim.dt))
    while ticks < limit:
        sim.set_setpoint(start)
        sim.step(_SETTLE_CHUNK)
        ticks += _SETTLE_CHUNK
        if ticks < min_ticks:
            continue
        x = sim._x
        d = math.sqrt(sum((x[X_PX + i] - start[i]) ** 2 for i in range(3)))
        v = math.sqrt(sum(x[X_VX + i] ** 2 for i in range(3)))
        if d <= tol and v <= SETTLE_SPEED:
            break
    return ticks
