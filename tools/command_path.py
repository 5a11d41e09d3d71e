"""What the command path does to tracking: setpoints vs goTos every 1, 2, 3 frames (development tool).

Usage (about 90 s of real time per flight: the Crazyflie path flies in real time):

    python tools/command_path.py [--trials S2-T4,S3-T3] [--controllers mellinger,pid] [--out runs/command_path]

Flies each trial with each controller on ``--vehicle crazyflie:emulated`` (the CRTP emulator behind the
gateway), ``--stream setpoint`` and ``--stream goto --goto-every 1|2|3``, one flight after another on a
free instance (tests/instances.py, so test runs beside it keep their ports), skipping flights whose
metrics.json exists; then prints docs/command_path.md's table (MSE x/z, ratio to setpoint, lag) and, per
trial, the acceleration feedforward the model planner gives at 100 Hz for each goTo period (the unplaced
ankle path; ``--peaks-only`` prints just these, in a second).
"""

from __future__ import annotations

import argparse
import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from firmware_model.crtp.high_level import GO_TO_2, Goal, HighLevelCommander  # noqa: E402
from firmware_model.crtp.packet import PORT_SETPOINT_HL, Packet  # noqa: E402

PATHS = ("setpoint", "1", "2", "3")  # --stream setpoint, then goto every N
HL_S = 0.01  # s: RATE_HL_COMMANDER, 100 Hz (firmware_model/crtp/vehicle.py HL_PERIOD_S)


def fly(trial: str, controller: str, path: str, out: Path) -> None:
    """Fly one run into ``out`` unless its metrics.json exists."""
    from instances import held_instance

    if (out / "metrics.json").exists():
        return
    stream = ["--stream", "setpoint"] if path == "setpoint" else ["--stream", "goto", "--goto-every", path]
    with held_instance() as n:
        argv = [sys.executable, "-m", "hil", "fly", trial, "--vehicle", "crazyflie:emulated", "--controller",
                controller, *stream, "--instance", str(n), "--out", str(out)]
        log = out.with_suffix(".log")
        with log.open("w") as fh:
            code = subprocess.call(argv, cwd=ROOT, stdout=fh, stderr=subprocess.STDOUT, timeout=400)
    print(f"{trial} {controller} {path}: exit {code}", flush=True)


def table(trials: list[str], controllers: list[str], root: Path) -> list[str]:
    """Return the markdown rows of the flown runs."""
    rows = ["| trial | controller | path | MSE x | MSE z [1e-3 m^2] | x vs setpoint | lag x / z [s] |",
            "|---|---|---|---:|---:|---:|---:|"]
    for trial in trials:
        for c in controllers:
            base = None
            for path in PATHS:
                f = root / f"{trial}-{c}-{path}" / "metrics.json"
                if not f.exists():
                    continue
                m = json.loads(f.read_text())
                mx, mz = m["mse"]["x"] * 1e3, m["mse"]["z"] * 1e3
                base = base or mx
                name = "setpoint" if path == "setpoint" else f"goto every {path}"
                rows.append(f"| {trial} | {c} | {name} | {mx:.3f} | {mz:.3f} | {mx / base:.1f}x | "
                            f"{m['lag_s']['x']:.2f} / {m['lag_s']['z']:.2f} |")
    return rows


def planner_peaks(trial: str) -> list[str]:
    """Return the model planner's |acc x| (p99, max) when ``trial`` is streamed as goTos every 1, 2, 3 frames."""
    from trajectories import load_trajectory

    traj = load_trajectory(trial)
    t, x, z = np.asarray(traj.t), np.asarray(traj.x), np.asarray(traj.z)
    dt = 1.0 / traj.fps
    ref = np.abs(np.gradient(np.gradient(x, dt), dt))
    out = [f"{trial}: the ankle's |acc x| p99 {np.percentile(ref, 99):.2f} m/s^2"]
    for n in (1, 2, 3):
        hl = HighLevelCommander()
        here = Goal((float(x[0]), 0.0, 1.0 + float(z[0])), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        acc, k = [], 0
        for i in range(int((t[-1] - t[0]) / HL_S)):
            now = i * HL_S
            while k < len(t) and t[k] - t[0] <= now + 1e-9:  # the goTos sent up to now (hil/session/session.py)
                j = min(k + n, len(t) - 1)
                d = struct.pack("<BBBBfffff", GO_TO_2, 0, 0, 0, x[j], 0.0, 1.0 + z[j], 0.0, n * dt)
                hl.handle(Packet(PORT_SETPOINT_HL, 0, d), float(t[k] - t[0]), here)
                k += n
            g = hl.goal(now)
            if g is not None:
                acc.append(abs(g.acc[0]))
        a = np.asarray(acc)
        out.append(f"  goto every {n}: planner |acc x| p99 {np.percentile(a, 99):.1f}, max {a.max():.1f} m/s^2")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", default="S2-T4,S3-T3")
    ap.add_argument("--controllers", default="mellinger,pid")
    ap.add_argument("--out", type=Path, default=Path("runs/command_path"))
    ap.add_argument("--peaks-only", action="store_true")
    args = ap.parse_args(argv)
    trials, controllers = args.trials.split(","), args.controllers.split(",")
    if not args.peaks_only:
        args.out.mkdir(parents=True, exist_ok=True)
        for trial in trials:
            for c in controllers:
                for path in PATHS:
                    fly(trial, c, path, args.out / f"{trial}-{c}-{path}")
        print("\n".join(table(trials, controllers, args.out)))
    for trial in trials:
        print("\n".join(planner_peaks(trial)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
