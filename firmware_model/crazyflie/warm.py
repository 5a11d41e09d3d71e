"""Fill numba's on-disk cache with the flight stack's compiled kernels once, before many processes need them.

A fresh checkout has no cache, so every process that flies compiles the kernels itself: `hil emulate` starts in
17 s of CPU cold and 1.8 s warm (2026-12-24, this machine). A test suite that starts four emulators at once on a
clean clone compiles them four times over. ``warm()`` compiles what the processes load: each controller's
simulation kernel (``simulate_track``, the batch path and the envelope check) and its step loop (``Simulator``,
the emulators), and the Kalman filter's stream replay (``kalman.replay``, tests/test_kalman_golden.py). Run by
the test suite before its workers start (tests/conftest.py), or by hand:
``python -m firmware_model.crazyflie.warm``.
"""

from __future__ import annotations

import numpy as np

from firmware_model.crazyflie.kalman import kalman_state, replay
from firmware_model.crazyflie.simulator import Simulator, simulate_track
from firmware_model.options import Controller


def warm() -> None:
    """Compile (or load) every controller's kernels: a 0.2 s track and 10 loop steps each."""
    t = np.arange(0.0, 0.2, 0.05)
    pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    for controller in Controller:
        simulate_track(None, controller.value, t, pos, settle_s=0.1)
        sim = Simulator(controller=controller.value)
        sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
        sim.step(10)
    init = np.array([0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    replay(kalman_state(), init, np.zeros((2, 6)), np.ones(2), np.zeros((2, 8)), 0.01, 0.0045, True, np.zeros((2, 6)))


if __name__ == "__main__":
    warm()
