"""Golden vectors of the real crazyflie-firmware high-level planner (planner.c, pptraj.c), one file per release.

Usage (development machine, gcc installed; nothing of the firmware enters the repository):

    python tools/planner_golden.py /path/to/crazyflie-firmware --tag 2026.08 [--out tests/data]

Compiles the checkout's planner (tools/planner_build.py), flies ``SCRIPT`` through it (takeoff with a
yaw turn, go_to absolute, a go_to while the previous one flies, relative, linear (2026.08; 2023.02 has
none: flown non-linear), two trajectories started relative (with relative yaw on 2026.08), one
reversed, with timescales, a 50 ms goTo, land, a go_to from the idle planner, stop) and samples the
setpoint at 1 kHz. Writes numbers only,
``planner_golden_<tag>.npz``:

- ``events`` (E x 12, float64): t (s), command code (``CODES``), then its arguments as the firmware's
  command packets order them (go_to: relative, linear, x, y, z, yaw, duration; takeoff/land: height,
  yaw, use_current, duration; start_trajectory: relative, relative_yaw, reversed, timescale, piece
  set index), NaN-padded;
- ``pieces`` (2 x 2 x 33, float32): the two trajectories' struct poly4d pieces;
- ``state`` (7): the state (x y z vx vy vz yaw) the planner sees while stopped;
- ``t`` (N, float32 seconds as the firmware's clock) and ``out`` (N x 13, float32: valid, pos[3],
  vel[3], acc[3], yaw, omega_z, planner state) of crtpCommanderHighLevelGetSetpoint at each t.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from planner_build import Planner  # noqa: E402

CODES = {"takeoff": 1, "land": 2, "go_to": 3, "start_trajectory": 4, "stop": 5}
STATE = (0.1, -0.2, 0.0, 0.0, 0.0, 0.0, 0.3)  # m, m/s, rad: where the idle vehicle stands
T0, T1, RATE_HZ = 10.0, 28.0, 1000.0
SCRIPT = (  # (t s, command, args)
    (10.0, "takeoff", (0.5, 0.0, 0.0, 2.0)),
    (12.5, "go_to", (0.0, 0.0, 0.4, 0.1, 0.6, 0.5, 1.5)),
    (13.2, "go_to", (0.0, 0.0, -0.2, 0.3, 0.7, -0.4, 1.0)),  # while the previous flies
    (14.5, "go_to", (1.0, 0.0, 0.1, -0.1, 0.05, 0.2, 0.8)),  # relative
    (15.5, "go_to", (0.0, 1.0, 0.0, 0.0, 0.8, 0.0, 1.2)),  # linear
    (17.0, "start_trajectory", (1.0, 1.0, 0.0, 1.5, 0.0)),  # relative (and relative yaw), 1.5x slower
    (20.5, "start_trajectory", (1.0, 0.0, 1.0, 0.8, 1.0)),  # relative, reversed, 0.8x
    (22.5, "go_to", (0.0, 0.0, 0.3, 0.2, 0.6, 0.0, 0.05)),  # a 50 ms goTo, as one video frame's
    (23.0, "land", (0.0, 0.0, 1.0, 2.0)),
    (25.5, "go_to", (0.0, 0.0, 0.2, 0.0, 0.4, 1.0, 1.0)),  # from the idle planner: starts at the state
    (27.0, "stop", ()),
)


def pieces(seed: int = 7) -> np.ndarray:
    """Return two 2-piece Poly4D trajectories (float32 coefficients), smooth enough to fly."""
    rng = np.random.default_rng(seed)
    out = np.zeros((2, 2, 33), dtype=np.float32)
    for s in range(2):
        for k in range(2):
            c = rng.uniform(-1.0, 1.0, (4, 8)) / (1.0 + np.arange(8)) ** 2
            c[2, 0] += 0.6
            out[s, k, :32] = c.ravel()
            out[s, k, 32] = (1.0, 0.7)[k]
    return out


def events(linear: bool) -> np.ndarray:
    """Return SCRIPT as rows (see the module docstring); without ``linear`` (2023.02) the linear goTo is flown
    non-linear and the relative-yaw trajectory without relative yaw (that release has neither)."""
    rows = np.full((len(SCRIPT), 12), np.nan)
    for r, (t, cmd, args) in zip(rows, SCRIPT, strict=True):
        r[0], r[1] = t, CODES[cmd]
        a = list(args)
        if cmd in ("go_to", "start_trajectory") and not linear:
            a[1] = 0.0
        r[2:2 + len(a)] = a
    return rows


def fly(p: Planner, ev: np.ndarray, sets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (t, out) of the planner flying ``ev`` at RATE_HZ."""
    n = int(round((T1 - T0) * RATE_HZ))
    ts = (T0 + np.arange(n) / RATE_HZ).astype(np.float32)
    out = np.zeros((n, 13), dtype=np.float32)
    p.init()
    p.setpoint(T0 - 0.01, STATE)  # the commander's loop has run before any command: the idle state is known
    k = 0
    for i, t in enumerate(ts):
        while k < len(ev) and ev[k, 0] <= float(t) + 1e-7:
            _command(p, ev[k], sets, float(t))
            k += 1
        out[i] = p.setpoint(float(t), STATE)
    return ts, out


def _command(p: Planner, e: np.ndarray, sets: np.ndarray, t: float) -> None:
    code, a = int(e[1]), e[2:]
    if code == CODES["takeoff"]:
        p.takeoff(a[0], a[1], bool(a[2]), a[3], t)
    elif code == CODES["land"]:
        p.land(a[0], a[1], bool(a[2]), a[3], t)
    elif code == CODES["go_to"]:
        p.go_to(bool(a[0]), bool(a[1]), a[2], a[3], a[4], a[5], a[6], t)
    elif code == CODES["start_trajectory"]:
        p.start_trajectory(sets[int(a[4])], a[3], bool(a[0]), bool(a[1]), bool(a[2]), t)
    else:
        p.stop()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("firmware", type=Path, help="crazyflie-firmware checkout of the release")
    ap.add_argument("--tag", required=True, help="the release's tag (firmware_model/crazyflie/release.py)")
    ap.add_argument("--out", type=Path, default=Path("tests/data"))
    args = ap.parse_args(argv)
    p = Planner(args.firmware)
    ev, sets = events(p.linear), pieces()
    t, out = fly(p, ev, sets)
    path = args.out / f"planner_golden_{args.tag}.npz"
    np.savez_compressed(path, events=ev, pieces=sets, state=np.array(STATE), t=t, out=out)
    print(f"{path}: {len(t)} samples, {len(ev)} commands")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
