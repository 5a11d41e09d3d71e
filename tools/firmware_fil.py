"""Firmware in the loop: the real firmware's controller and motor chain (tools/firmware_build.py) flying our dynamics.

``fly(fw, controller, setpoints)`` runs the same tick as firmware_model/crazyflie/kernel.py
(commander watchdog, estimate model, controller, motor chain, rigid body), with the
controller and the motor chain (powerDistribution -> batteryCompensation -> cap ->
8-bit PWM) replaced by the compiled firmware; the rest is the project's own code, so a
difference between ``fly`` and ``fly_model`` is a difference of controller + mixer only.

Usage (the comparison table of docs/fidelity.md), the checkout being release ``--tag``:
    python tools/firmware_fil.py /path/to/crazyflie-firmware [--tag 2023.02] [--model cf2.0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from firmware_build import Firmware  # noqa: E402

from firmware_model.crazyflie.commander import K_TICK, SP_MODE, SP_STAMP, SP_VX, SP_X, SP_YAW, effective_setpoint  # noqa: E402
from firmware_model.crazyflie.dynamics import X_PX, dynamics_step  # noqa: E402
from firmware_model.crazyflie.estimate import estimate_update  # noqa: E402
from firmware_model.crazyflie.mixer import pwm_to_thrust  # noqa: E402
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2, variant  # noqa: E402
from firmware_model.crazyflie.release import DEFAULT_RELEASE, RELEASES  # noqa: E402
from firmware_model.crazyflie.simulator import DT, Simulator  # noqa: E402
from trajectories.errors import InputError  # noqa: E402

CONTROLLERS = ("pid", "mellinger", "lee")


def _apply(sim: Simulator, row: np.ndarray) -> None:
    # row: x y z vx vy vz ax ay az yaw; stamped now (a host streaming every tick).
    sim._sp[SP_X:SP_X + 3] = row[0:3]
    sim._sp[SP_VX:SP_VX + 6] = row[3:9]
    sim._sp[SP_YAW] = row[9]
    sim._sp[SP_STAMP] = sim.t


def release_params(tag: str, base: CrazyflieParams | None = None) -> CrazyflieParams:
    """Return ``base`` (default: the default vehicle) running firmware release ``tag``."""
    return (base or crazyflie2()).with_overrides({"firmware": tag})


def fly(fw: Firmware | None, controller: str, start, setpoints: np.ndarray, record=None,
        params: CrazyflieParams | None = None) -> np.ndarray:
    """Return the true positions (N, 3) flying ``setpoints`` (N, 10), one row per 1 ms tick, from a hover at ``start``.

    ``fw`` None: the project's own compiled loop (firmware_model). ``record(spe, est, ctl, motors)``, if
    given, is called each tick with the controller's inputs and the firmware's outputs. ``params``: the
    vehicle, with the firmware release the model emulates (default: the default vehicle, 2026.08).
    """
    sim = Simulator(params or crazyflie2(), controller)
    sim.reset(pos=tuple(start), flying=True)
    n = setpoints.shape[0]
    out = np.zeros((n, 3))
    which = CONTROLLERS.index(controller)
    if fw is not None:
        fw.init(which)
        fw.lib.h_set_supply(sim.params.battery_voltage)
    x, p, sp, spe, k, em, ebuf, ext, est, g, s, ctl, pwm, fcmd, _kf = sim._arrays
    for j in range(n):
        _apply(sim, setpoints[j])
        if fw is None:
            sim.step(1)
        else:
            i = int(k[K_TICK])
            effective_setpoint(i * DT, sp, k, spe)
            estimate_update(i, i * DT, x, em, ebuf, k, ext, est)
            c = fw.control(which, spe, est, i)
            if spe[SP_MODE] == 2.0 or k[1] == 0.0:
                fcmd[:] = 0.0
                m = None
            else:
                m = fw.motors(c, sim.params.battery_voltage)
                pwm[0:4] = m[8:12]
                pwm_to_thrust(pwm, p, fcmd)
            if record is not None:
                record(spe.copy(), est.copy(), c, m)
            dynamics_step(x, p, fcmd, DT)
            k[K_TICK] = i + 1
        out[j] = x[X_PX:X_PX + 3]
    return out


def _placed(trial_id: str) -> tuple[tuple[float, float, float], np.ndarray]:
    """Return (start, setpoints at 1 kHz) of bundled trial ``trial_id`` placed as hil simulate places it."""
    from safety.placement import place  # position mode, the default profile
    from safety.profile import load_profile
    from trajectories import load_trajectory

    placed = place(load_trajectory(trial_id), load_profile(None))
    t = placed.t - placed.t[0]
    tt = np.arange(0.0, t[-1], DT)
    rows = np.zeros((tt.shape[0], 10))
    for c in range(3):
        rows[:, c] = np.interp(tt, t, placed.pos[:, c])
    return tuple(rows[0, 0:3]), rows


def cases(every_trial: bool = False) -> dict[str, tuple[tuple[float, float, float], np.ndarray]]:
    """Return the comparison cases: name -> (start, setpoints (N, 10) at 1 kHz).

    The two steps and S2-T4; ``every_trial``: the two steps and all 13 bundled trials.
    """
    out = {}
    n = 4000
    z = np.zeros((n, 10))
    z[:, 2] = 1.0
    z[200:, 2] = 2.0
    out["z step 1 m"] = ((0.0, 0.0, 1.0), z)
    xs = np.zeros((n, 10))
    xs[:, 2] = 1.0
    xs[200:, 0] = 0.2
    out["x step 20 cm"] = ((0.0, 0.0, 1.0), xs)
    from trajectories.dataset import bundled_ids

    for trial_id in bundled_ids() if every_trial else ("S2-T4",):
        out[trial_id] = _placed(trial_id)
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the FIL comparison table: max |firmware-in-the-loop - firmware_model| per case and controller (mm)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("firmware", type=Path, help="crazyflie-firmware checkout of release --tag")
    ap.add_argument("--tag", default=DEFAULT_RELEASE, help=f"its release ({', '.join(sorted(RELEASES))})")
    ap.add_argument("--model", default=None, help="vehicle body (params.VARIANTS; default cf2.1+)")
    ap.add_argument("--every-trial", action="store_true", help="all 13 bundled trials, not only S2-T4")
    args = ap.parse_args(argv)
    try:
        params = release_params(args.tag, None if args.model is None else variant(args.model, where="--model"))
    except InputError as exc:
        print(f"error: {str(exc).replace('[vehicle].firmware', '--tag')}", file=sys.stderr)
        return 2
    fw = Firmware(args.firmware)
    print(f"firmware {args.tag}, body {args.model or 'cf2.1+'}")
    print("| case | controller | max |FIL - model| (mm) | RMS (mm) | FIL overshoot/peak (m) |")
    print("|---|---|---:|---:|---:|")
    worst = (0.0, "")
    n = 0
    for name, (start, rows) in cases(args.every_trial).items():
        for c in RELEASES[args.tag].controllers:
            a = fly(fw, c, start, rows, params=params)
            b = fly(None, c, start, rows, params=params)
            d = np.linalg.norm(a - b, axis=1) * 1e3
            print(f"| {name} | {c} | {d.max():.4f} | {np.sqrt(np.mean(d * d)):.4f} | {a[:, 2].max():.4f} |", flush=True)
            worst = max(worst, (float(d.max()), f"{name} {c}"))
            n += 1
    print(f"{n} cases, max {worst[0]:.4f} mm ({worst[1]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
