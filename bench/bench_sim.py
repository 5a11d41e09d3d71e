"""The emulator's speed: physics steps/s and real-time factor per controller, numba compile time, rotorpy side by side.

What is measured (one vehicle, one core, firmware rates: 1 kHz physics, 500 Hz
attitude, 100 Hz position):

- ``simulate_track`` (the batch path of ``hil simulate``/``campaign``) on a
  bundled trial placed 1 m up, warm (compiled), best of 3;
- ``Simulator.step(10)`` called from Python at 100 Hz, as the MAVLink vehicle
  drives it (per-call overhead included);
- cold start: a fresh process with an empty numba cache (NUMBA_CACHE_DIR in a
  temporary directory, so the project's cache is untouched) importing the
  simulator and flying one short track per controller: compile time as CI
  pays it; then the same in a second process with that cache filled;
- rotorpy (optional: ``.venv/bin/pip install rotorpy``): its Multirotor + SE3
  controller flying the same setpoints at 500 Hz (its solve_ivp per step),
  reported as steps/s and real-time factor, and our ratio to it.

Target: >= 200x real time for one vehicle at firmware rates.
Usage: ``python -m bench sim [--quick]``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np

import bench

TARGET_RTF = 200.0
TRIAL = "S2-T4"
ROTORPY_DT = 0.002  # s: 500 Hz, the rate the issue quotes rotorpy at
ROTORPY_MAX_S = 4.0  # s of flight for rotorpy (it runs near real time; the ratio needs no more)


def _track() -> tuple[np.ndarray, np.ndarray]:
    from trajectories import load_trajectory

    traj = load_trajectory(TRIAL)
    pos = np.stack([traj.x - traj.x[0], np.zeros(traj.n), 1.0 + traj.z - traj.z[0]], axis=1)
    return np.asarray(traj.t - traj.t[0]), pos


def _ours(controller: str, t: np.ndarray, pos: np.ndarray, repeats: int,
          kalman: bool = False) -> tuple[float, float, int]:
    from firmware_model.crazyflie.estimate import EstimateModel
    from firmware_model.crazyflie.simulator import _SETTLED, simulate_track

    # kalman: the firmware's filter on 100 Hz mocap 18 ms late, the default (datasheet) IMU noise
    em = EstimateModel(model="kalman", rate_hz=100.0, latency_s=0.018, pos_noise_m=0.0005) if kalman else None
    simulate_track(None, controller, t[:5], pos[:5], settle_s=0.01, estimate=em)  # compile / load from cache
    best = float("inf")
    steps = 0
    for _ in range(repeats):
        _SETTLED.clear()  # steps count the settle's ticks: fly them, not a remembered settle
        r = simulate_track(None, controller, t, pos, estimate=em)
        best = min(best, r.wall_s)
        steps = r.steps
    return steps / best, steps * 1e-3 / best, steps


def _stepped(controller: str, seconds: float) -> float:
    from firmware_model.crazyflie.simulator import Simulator

    sim = Simulator(controller=controller)
    sim.reset(pos=(0.0, 0.0, 1.0), flying=True)
    sim.step(10)
    n = int(seconds * 100)
    start = time.perf_counter()
    for i in range(n):
        sim.set_setpoint((0.1 * np.sin(i * 0.05), 0.0, 1.0))
        sim.step(10)
    return n * 10 / (time.perf_counter() - start)


_COLD = textwrap.dedent("""
    import time, numpy as np
    t0 = time.perf_counter()
    from firmware_model.crazyflie.simulator import simulate_track, Simulator
    t1 = time.perf_counter()
    t = np.arange(0.0, 0.2, 0.05); pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    for c in ("pid", "mellinger", "lee"):
        simulate_track(None, c, t, pos, settle_s=0.1)
        s = Simulator(controller=c); s.reset(pos=(0, 0, 1), flying=True); s.step(10)
    print(f"{t1 - t0:.3f} {time.perf_counter() - t1:.3f}")
""")


def _cold_start() -> list[tuple[float, float]]:
    out = []
    with tempfile.TemporaryDirectory(prefix="kickflight-numba-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for _ in range(2):
            res = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, timeout=600)
            if res.returncode != 0:
                raise RuntimeError(res.stderr.strip().splitlines()[-1] if res.stderr else "cold start failed")
            imp, comp = (float(v) for v in res.stdout.split())
            out.append((imp, comp))
    return out


def _step_figures(controller: str, axis: int, size: float = 0.2) -> tuple[float, float, float, float]:
    """Return (overshoot %, 90 % rise s, 5 % settling s, error at 4 s in mm) of a ``size`` m step from hover."""
    from firmware_model.crazyflie.simulator import simulate_track

    t = np.arange(0.0, 6.0, 0.01)
    pos = np.tile([0.0, 0.0, 1.0], (t.size, 1))
    pos[1:, axis] += size
    y = simulate_track(None, controller, t, pos).pos[:, axis] - pos[0, axis]
    err = y - size
    outside = np.nonzero(np.abs(err) > 0.05 * size)[0]
    if not outside.size:
        settle = 0.0
    else:
        settle = float("inf") if outside[-1] == t.size - 1 else t[outside[-1] + 1]  # inf: not within 6 s
    return 100.0 * (y.max() - size) / size, t[np.argmax(y > 0.9 * size)], settle, 1e3 * err[400]


def _rotorpy(t: np.ndarray, pos: np.ndarray) -> tuple[float, float, int] | None:
    try:
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    duration = min(float(t[-1]), ROTORPY_MAX_S)
    hover = np.sqrt(quad_params["mass"] * 9.81 / 4.0 / quad_params["k_eta"])
    state = {"x": pos[0].copy(), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
             "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    vehicle = Multirotor(quad_params, initial_state=state)
    ctrl = SE3Control(quad_params)
    n = int(round(duration / ROTORPY_DT))
    start = time.perf_counter()
    k = 0
    for i in range(n):
        now = i * ROTORPY_DT
        while k + 1 < t.size and t[k + 1] <= now:
            k += 1
        flat = {"x": pos[k], "x_dot": np.zeros(3), "x_ddot": np.zeros(3), "x_dddot": np.zeros(3),
                "x_ddddot": np.zeros(3), "yaw": 0.0, "yaw_dot": 0.0}
        state = vehicle.step(state, ctrl.update(now, state, flat), ROTORPY_DT)
    wall = time.perf_counter() - start
    return n / wall, n * ROTORPY_DT / wall, n


def main(argv: list[str]) -> None:
    quick = "--quick" in argv
    t, pos = _track()
    print(f"trajectory {TRIAL}: {t[-1]:.1f} s, {t.size} setpoints; physics 1 kHz, attitude 500 Hz, position 100 Hz")
    rows = []
    for c in ("pid", "mellinger", "lee"):
        sps, rtf, steps = _ours(c, t, pos, 1 if quick else 3)
        rows.append((c, sps, rtf, steps))
    for c in ("pid", "mellinger"):
        sps, rtf, steps = _ours(c, t, pos, 1 if quick else 3, kalman=True)
        rows.append((f"{c}, [estimate] model = kalman", sps, rtf, steps))
    stepped = _stepped("pid", 2.0 if quick else 10.0)
    rp = _rotorpy(t, pos)
    cold = _cold_start()

    print()
    print("| path | steps/s | real-time factor | target >= 200x | vs rotorpy |")
    print("|---|---:|---:|---|---:|")
    rp_rtf = rp[1] if rp else None

    def row(name: str, sps: float, rtf: float) -> None:
        verdict = "met" if bench.target(f"{name} real-time factor", rtf, TARGET_RTF, higher_is_better=True) else "MISSED"
        ratio = f"{rtf / rp_rtf:,.0f}x" if rp_rtf else "n/a"
        print(f"| {name} | {sps:,.0f} | {rtf:,.0f}x | {verdict} | {ratio} |")

    for c, sps, rtf, _ in rows:
        row(f"simulate_track {c}", sps, rtf)
    row("Simulator.step(10) pid, from Python", stepped, stepped * 1e-3)
    if rp:
        print(f"| rotorpy Multirotor + SE3Control, 500 Hz, first {rp[2] * ROTORPY_DT:.0f} s of {TRIAL} "
              f"| {rp[0]:,.0f} | {rp[1]:.2f}x | baseline | 1x |")
    else:
        print("| rotorpy | rotorpy not installed | - | - | to compare: .venv/bin/pip install rotorpy |")
    print()
    print("| 20 cm step from hover | overshoot | 90 % rise | 5 % settling | error at 4 s |")
    print("|---|---:|---:|---:|---:|")
    for c in ("pid", "mellinger", "lee"):
        for axis, name in ((0, "x"), (2, "z")):
            ov, rise, settle, e4 = _step_figures(c, axis)
            st = f"{settle:.2f} s" if settle != float("inf") else "> 6 s (integrator tail)"
            print(f"| {c} {name} | {ov:.1f} % | {rise:.2f} s | {st} | {e4:+.1f} mm |")
    print()
    print("| numba start | import (s) | compile or cache load, 3 controllers x 2 paths (s) |")
    print("|---|---:|---:|")
    print(f"| cold (empty cache, as CI) | {cold[0][0]:.2f} | {cold[0][1]:.2f} |")
    print(f"| cached (second process) | {cold[1][0]:.2f} | {cold[1][1]:.2f} |")
