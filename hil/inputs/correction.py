"""CORRECTION.csv: learned setpoint corrections (docs/CONTRACT.md, "Tracking").

    # kickflight-correction v1
    # trajectory: S2-T4
    # controller: mellinger
    t,dx,dy,dz
    0.000000,0.000000,0.000000,0.000000

One row per setpoint of the trajectory (m, lab frame, z up), added to the
feedforward setpoints (`hil.replay.tracking.command`) before the guard. Reading
refuses anything else with an `InputError` naming the file and line (exit 2):
a value beyond ``MAX_CORRECTION_M`` on any axis, a non-regular file or one over
``MAX_CORRECTION_BYTES`` (`trajectories.files.read_input_file`). `check_fits`
refuses a correction made for another trajectory, controller or time grid.
`bound_problem` is the same bound for a correction about to be written (`hil learn`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.rundir.directory import write_atomic
from trajectories.errors import InputError
from trajectories.files import MAX_TRAJECTORY_BYTES, read_input_text

MAGIC = "# kickflight-correction v1"
COLUMNS = "t,dx,dy,dz"
T_TOL_S = 1e-5  # s: a row's t must match the setpoint's within this
# m, per axis: what a correction may move a setpoint. ILC corrects tracking error: on the emulator the learned
# corrections of the bundled trials stay within ~2 cm (S2-T4, mellinger: 1.2 cm in x, 0.4 cm in z), a real
# Crazyflie's lag is ~0.1-0.2 s at <= 1 m/s; 0.5 m is a quarter of the default fence's 2 m, far beyond tracking
# error and short of the fence: a larger value is a wrong file, not a correction.
MAX_CORRECTION_M = 0.5
# bytes: one row per setpoint (~45 bytes, 9 decimals per axis) of the largest trajectory accepted
MAX_CORRECTION_BYTES = 2 * MAX_TRAJECTORY_BYTES


@dataclass(frozen=True, eq=False)
class Correction:
    """Per-setpoint position corrections for one trajectory and controller."""

    trajectory: str
    controller: str
    t: np.ndarray  # (N,) s from the first setpoint
    delta: np.ndarray  # (N, 3) m, lab frame z up
    source: str = "<memory>"  # the file it was read from


def format_correction(c: Correction) -> str:
    """Return the CSV text of ``c``."""
    lines = [MAGIC, f"# trajectory: {c.trajectory}", f"# controller: {c.controller}", COLUMNS]
    for t, (dx, dy, dz) in zip(c.t.tolist(), c.delta.tolist(), strict=True):
        lines.append(f"{t:.6f},{dx:.9f},{dy:.9f},{dz:.9f}")
    return "\n".join(lines) + "\n"


def write_correction(path: str | Path, c: Correction) -> Path:
    """Write ``c`` to ``path`` atomically; return the path."""
    p = Path(path)
    if p.parent and not p.parent.exists():
        p.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(p, format_correction(c))
    return p


def read_correction(path: str | Path) -> Correction:
    """Return the Correction in ``path``; InputError ``FILE: line N: reason`` on anything malformed."""
    p = Path(path)
    text = read_input_text(p, "correction file", MAX_CORRECTION_BYTES)
    lines = text.splitlines()
    if not lines or lines[0].strip() != MAGIC:
        raise InputError(f"{p}: line 1: expected {MAGIC!r} (a CORRECTION.csv from `hil learn`)")
    meta: dict[str, str] = {}
    i = 1
    while i < len(lines) and lines[i].startswith("#"):
        key, sep, value = lines[i][1:].partition(":")
        if sep:
            meta[key.strip()] = value.strip()
        i += 1
    for key in ("trajectory", "controller"):
        if not meta.get(key):
            raise InputError(f"{p}: missing the '# {key}: ...' comment line")
    if i >= len(lines) or lines[i].strip() != COLUMNS:
        raise InputError(f"{p}: line {i + 1}: expected the column header {COLUMNS!r}")
    rows = _rows(p, lines, i + 1)
    arr = np.asarray(rows, dtype=np.float64).reshape(-1, 4)
    return Correction(meta["trajectory"], meta["controller"], arr[:, 0].copy(), arr[:, 1:].copy(), str(p))


def _rows(p: Path, lines: list[str], first: int) -> list[list[float]]:
    rows: list[list[float]] = []
    prev = -math.inf
    for n, line in enumerate(lines[first:], start=first + 1):
        if not line.strip():
            continue
        cells = line.split(",")
        if len(cells) != 4:
            raise InputError(f"{p}: line {n}: expected 4 values t,dx,dy,dz, got {len(cells)}")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            raise InputError(f"{p}: line {n}: not a number in {line.strip()!r}") from None
        for name, v in zip(("t", "dx", "dy", "dz"), vals, strict=True):
            if not math.isfinite(v):
                raise InputError(f"{p}: line {n}: {name} is {v}: must be finite")
            if name != "t" and abs(v) > MAX_CORRECTION_M:
                raise InputError(f"{p}: line {n}: {name} = {v:g} m is beyond the {MAX_CORRECTION_M:g} m a correction "
                                 f"may move a setpoint (docs/CONTRACT.md)")
        if not vals[0] > prev:
            raise InputError(f"{p}: line {n}: t = {vals[0]:g} s does not increase (previous {prev:g} s)")
        prev = vals[0]
        rows.append(vals)
    if not rows:
        raise InputError(f"{p}: no correction rows after the header")
    return rows


def bound_problem(delta: np.ndarray) -> str | None:
    """Return why the (N, 3) m corrections ``delta`` break the bound of a CORRECTION.csv (row, axis), or None."""
    d = np.asarray(delta, dtype=np.float64)
    bad = ~np.isfinite(d) | (np.abs(d) > MAX_CORRECTION_M)
    if not bad.any():
        return None
    k, axis = (int(i) for i in np.argwhere(bad)[0])
    return (f"row {k + 1}: d{'xyz'[axis]} = {d[k, axis]:g} m is beyond the {MAX_CORRECTION_M:g} m "
            f"a correction may move a setpoint")


def check_fits(c: Correction, trajectory: str, controller: str, t: np.ndarray) -> np.ndarray:
    """Return the (N, 3) deltas of ``c`` for setpoint times ``t`` (from 0); InputError when made for another run."""
    if c.trajectory != trajectory:
        raise InputError(f"{c.source}: learned for trajectory {c.trajectory!r}, not {trajectory!r}")
    if c.controller != controller:
        raise InputError(f"{c.source}: learned for controller {c.controller!r}, not {controller!r}")
    t = np.asarray(t, dtype=np.float64)
    if c.t.shape[0] != t.shape[0]:
        raise InputError(f"{c.source}: {c.t.shape[0]} rows, the trajectory has {t.shape[0]} setpoints")
    bad = np.abs(c.t - t) > T_TOL_S
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{c.source}: row {k + 1}: t = {c.t[k]:.6f} s, the setpoint is at {t[k]:.6f} s")
    return c.delta
