"""Golden vectors from the real crazyflie-firmware: controllers, both mixers, battery compensation, cap, 8-bit PWM.

Usage (development machine, gcc installed; nothing of the firmware enters the repository):

    python tools/firmware_golden.py /path/to/crazyflie-firmware --tag 2026.08 [--out tests/data]

The checkout is the release ``--tag`` (a key of firmware_model/crazyflie/release.py
RELEASES; e.g. ``git archive 2023.02 | tar -x -C /tmp/cf-2023.02``). Compiles it
(tools/firmware_build.py) for the default CF2.1+ build and the legacy-propeller build
(one and the same motor chain before 2025's thrust rework), drives it through ctypes
and writes numbers only, one pair of files per release:

- ``firmware_golden_<tag>.npz``: arrays (float32: the firmware computes in float32, so every
  input is a float32 value and every output one the firmware produced);
- ``firmware_golden_<tag>_meta.json``: the tag, the firmware commit, the builds and their
  constants (null where the release has none), and what each array holds.

Arrays. Controller inputs are rows of 25: the project's setpoint (commander.SP_*, 12)
then estimate (estimate.E_*, 13); outputs are control_t in the mixer.CTL_* layout (9).
- ``ctl_fresh_<c>_in/out``: one call at tick 0 after a fresh init, per row;
- ``ctl_seq_<c>_in/out``: 1,000 consecutive ticks from one init, inputs recorded while the
  real controller flies our dynamics (tools/firmware_fil.py) through a step, feedforward,
  a level-out (mode 1), a stop (mode 2, the null setpoint) and estimate noise;
- ``mix_<build>_<legacy|ft>_in`` (control_t rows, 9), ``_vbat`` (battery V per row) and
  ``_out`` (18: uncapped[4], compensated[4], capped PWM[4], 8-bit duty[4], capped flag,
  filtered supply voltage), consecutive calls from the firmware's boot value (4.2 V).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from firmware_build import BUILDS, Firmware  # noqa: E402
from firmware_fil import CONTROLLERS, fly, release_params  # noqa: E402

from firmware_model.crazyflie.release import RELEASES, release  # noqa: E402
from trajectories.errors import InputError  # noqa: E402

F32 = np.float32


def _f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).astype(F32).astype(np.float64)


def fresh_inputs(rng: np.random.Generator, n: int) -> np.ndarray:
    """Return ``n`` random (setpoint, estimate) rows: tilts to 35 deg, rates to 4 rad/s, errors to 0.6 m."""
    rows = np.zeros((n, 25))
    for r in rows:
        r[0:3] = rng.uniform(-0.6, 0.6, 3) + (0.0, 0.0, 1.0)
        r[3:6] = rng.uniform(-1.0, 1.0, 3)
        r[6:9] = rng.uniform(-3.0, 3.0, 3)
        r[9] = rng.uniform(-np.pi, np.pi)
        # mode 0 only: a level-out right after boot depends on history (controller_pid's held yaw
        # setpoint); the sequences cover the level-out
        e = r[12:]
        e[0:3] = rng.uniform(-0.3, 0.3, 3) + (0.0, 0.0, 1.0)
        e[3:6] = rng.uniform(-1.0, 1.0, 3)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = rng.uniform(0.0, np.radians(35.0))
        e[6:10] = (np.cos(ang / 2), *(np.sin(ang / 2) * axis))
        e[10:13] = rng.uniform(-4.0, 4.0, 3)
    return _f32(rows)


def controller_fresh(fw: Firmware, rng: np.random.Generator, tag: str, n: int = 150) -> dict[str, np.ndarray]:
    """Return the ``ctl_fresh_*`` arrays of the controllers of release ``tag``."""
    out = {}
    for which, c in enumerate(CONTROLLERS):
        if c not in RELEASES[tag].controllers:
            continue
        rows = fresh_inputs(rng, n)
        res = []
        for r in rows:
            fw.init(which)
            res.append(fw.control(which, r[:12], r[12:], 0))
        out[f"ctl_fresh_{c}_in"], out[f"ctl_fresh_{c}_out"] = rows, np.array(res)
    return out


def _seq_setpoints(n: int) -> np.ndarray:
    sp = np.zeros((n, 10))
    sp[:, 2] = 1.0
    sp[50:, 0:3] = (0.25, -0.15, 1.4)
    sp[300:, 3:6] = (0.2, 0.1, 0.05)  # feedforward (pid ignores it, as the firmware)
    sp[300:, 6:9] = (0.5, -0.3, 0.2)
    sp[200:, 9] = 0.4
    return sp


def controller_sequences(fw: Firmware, rng: np.random.Generator, tag: str, n: int = 1000) -> dict[str, np.ndarray]:
    """Return the ``ctl_seq_*`` arrays: inputs recorded in the loop, then replayed from a fresh init."""
    out = {}
    for which, c in enumerate(CONTROLLERS):
        if c not in RELEASES[tag].controllers:
            continue
        rows: list[np.ndarray] = []

        def record(spe, est, ctl, motors, rows=rows):
            rows.append(np.concatenate([spe, est]))

        fly(fw, c, (0.0, 0.0, 1.0), _seq_setpoints(n), record=record, params=release_params(tag))
        inp = np.array(rows)
        inp[:, 12:15] += rng.normal(0.0, 0.001, (n, 3))  # estimate noise
        inp[:, 15:18] += rng.normal(0.0, 0.01, (n, 3))
        inp[:, 22:25] += rng.normal(0.0, 0.05, (n, 3))
        inp[700:850, 11] = 1.0  # a level-out: the watchdog's supervisorOverrideSetpoint
        inp[900:920, 11] = 2.0  # a stop (the null setpoint: motors off) of 20 ms, then position again
        inp = _f32(inp)
        fw.init(which)
        res = [fw.control(which, r[:12], r[12:], i) for i, r in enumerate(inp)]
        out[f"ctl_seq_{c}_in"], out[f"ctl_seq_{c}_out"] = inp, np.array(res)
    return out


def mixer_inputs(rng: np.random.Generator, n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (legacy control rows, force-torque control rows, battery V per row); saturating rows included."""
    leg = np.zeros((n, 9))
    leg[:, 1] = rng.uniform(0.0, 80000.0, n)
    leg[:, 2:5] = rng.integers(-20000, 20000, (n, 3))
    leg[::7, 2:5] = rng.integers(-32767, 32767, (len(leg[::7]), 3))
    ft = np.zeros((n, 9))
    ft[:, 0] = 1.0
    ft[:, 5] = rng.uniform(0.0, 0.9, n)
    ft[:, 6:8] = rng.uniform(-3e-3, 3e-3, (n, 2))
    ft[:, 8] = rng.uniform(-1e-3, 1e-3, n)
    # battery: settle at 3.7 V from the boot value, then a discharge to 3.0 V, a sag below 2 V and a recovery
    vbat = np.concatenate([np.full(n // 4, 3.7), np.linspace(4.2, 3.0, n // 4), np.full(n // 4, 3.0),
                           np.full(n // 8, 1.9), np.full(n - n // 4 * 3 - n // 8, 4.1)])
    return _f32(leg), _f32(ft), _f32(vbat)


def mixers(fw: Firmware, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Return the ``mix_*`` arrays of build ``fw.variant``."""
    out = {}
    key = "cf21plus" if fw.variant == "cf2.1+" else fw.variant
    leg, ft, vbat = mixer_inputs(rng)
    for mode, rows in (("legacy", leg), ("ft", ft)):
        fw.init(0)
        res = [fw.motors(r, v) for r, v in zip(rows, vbat)]
        out[f"mix_{key}_{mode}_in"], out[f"mix_{key}_{mode}_vbat"], out[f"mix_{key}_{mode}_out"] = rows, vbat, np.array(res)
    return out


def _commit(fw: Path) -> str:
    try:
        return subprocess.run(["git", "-C", str(fw), "rev-parse", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (subprocess.CalledProcessError, FileNotFoundError):
        return (fw / ".commit").read_text().strip() if (fw / ".commit").exists() else "unknown"


def main(argv: list[str] | None = None) -> int:
    """Write tests/data/firmware_golden_<tag>.npz and its _meta.json from checkout ``firmware`` of release ``tag``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("firmware", type=Path, help="crazyflie-firmware checkout of release --tag")
    ap.add_argument("--tag", required=True, help=f"its release tag ({', '.join(sorted(RELEASES))})")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "tests" / "data")
    ap.add_argument("--commit", help="firmware commit, when the checkout is not a git work tree")
    args = ap.parse_args(argv)
    try:
        tag = release(args.tag, where="--tag").tag
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    rng = np.random.default_rng(13)
    arrays: dict[str, np.ndarray] = {}
    consts = {}
    for build in BUILDS:
        fw = Firmware(args.firmware, build)
        consts[build] = fw.constants()
        if build == "cf2.1+":
            arrays.update(controller_fresh(fw, rng, tag))
            arrays.update(controller_sequences(fw, rng, tag))
        arrays.update(mixers(fw, rng))
    args.out.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out / f"firmware_golden_{tag}.npz", **{k: v.astype(F32) for k, v in arrays.items()})
    meta = {
        "firmware": "https://github.com/bitcraze/crazyflie-firmware",
        "tag": tag,
        "commit": args.commit or _commit(args.firmware),
        "tool": f"python tools/firmware_golden.py <checkout of {tag}> --tag {tag}",
        "builds": {b: {"kconfig": BUILDS[b], "constants": {k: (None if v != v else v) for k, v in consts[b].items()}}
                   for b in BUILDS},
        "controllers": [c for c in CONTROLLERS if c in RELEASES[tag].controllers],
        "arrays": sorted(arrays),
        "layout": __doc__.split("Arrays.", 1)[1].strip(),
    }
    (args.out / f"firmware_golden_{tag}_meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {len(arrays)} arrays to {args.out / f'firmware_golden_{tag}.npz'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
