"""Hostile CORRECTION.csv and GAINS.toml files, and what the loaders, the guard and a flight make of them.

Used by `python -m bench fuzz` (bench/bench_fuzz.py). Each file starts valid and gets 1-3
mutations drawn from what broke or could break a parser, a float conversion or a bound: see
``VALUES`` and the ``_mutate_*`` functions. Every file is written to disk and read through the
loaders every command uses (`hil.inputs.correction`, `hil.inputs.gains`), so the guarded reader
(`trajectories.files.read_input_file`) is in the path too.
"""

from __future__ import annotations

import os
import random
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from hil.batch.simulate import simulate_plan
from hil.inputs.correction import check_fits, read_correction
from hil.inputs.gains import load_gains
from hil.replay.plan import RunMode, build_plan, fence_problem, guarded_path
from hil.replay.tracking import command
from safety.profile import DEFAULT_PROFILE
from trajectories import load_trajectory
from trajectories.errors import KickflightError

TRIAL, CONTROLLER = "S2-T4", "pid"
# the cell values that broke or border a bound: overflow, NaN/inf spellings, subnormals, Python's
# numeric-literal quirks, Unicode digits, the correction bound (0.5 m) and the gain bands' edges
VALUES = ("nan", "NaN", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e400", "-1e400", "1" + "0" * 400,
          "5e-324", "1e-400", "0", "-0.0", "0.5", "-0.5", "0.5000001", "0.4999999", "3", "-3", "1e300",
          "0x10", "1_0", "", " ", "+.1", "1.", ".", "e5", "\u0661", "\U0001d7cf", "1e", "--1", "0.1.2", "true")
TOML_VALUES = ("1e308", "-1e308", "inf", "nan", "-inf", "1" + "0" * 400, "-" + "9" * 400, "0", "-0.0", "true",
               '"2.0"', "[1.0, 2.0]", "{a = 1}", "1979-05-27", "0x7fffffff", "1e400", "5e-324", "2.0", "4.0",
               "4.0000001", "1.0", "0.9999999", "1_000", "+inf", "0b1", "'''x'''")


@dataclass(frozen=True)
class FileCounts:
    """What became of the generated files."""

    files: int = 0
    corrections: int = 0
    gains: int = 0
    accepted: int = 0
    refused: int = 0  # a KickflightError: one `error:` line, exit 2 or 3
    internal: int = 0  # any other exception: an internal error (must be 0)
    guarded: int = 0  # accepted corrections whose plan went through fence_problem and the guard
    guarded_outside: int = 0  # guarded setpoints outside the fence minus the margin (must be 0)
    flights: int = 0  # accepted files flown in-process
    flights_outside: int = 0  # of those, flights whose true position left the fence (must be 0)
    seconds: float = 0.0
    first_internal: str = ""


def _valid_correction(rng: random.Random, t: np.ndarray) -> list[str]:
    amp = rng.choice((0.0, 0.001, 0.01, 0.1, 0.45))
    rows = [f"{v:.6f},{rng.uniform(-amp, amp):.9f},0.000000000,{rng.uniform(-amp, amp):.9f}" for v in t.tolist()]
    return ["# kickflight-correction v1", f"# trajectory: {TRIAL}", f"# controller: {CONTROLLER}", "t,dx,dy,dz", *rows]


def _mutate_correction(rng: random.Random, lines: list[str]) -> list[str]:
    k = rng.randrange(len(lines))
    what = rng.randrange(12)
    if what in (0, 1, 2, 3, 9) and len(lines) <= 4:
        what = 5  # no data row left to change: delete a line instead
    if what <= 3:  # a hostile value in a data cell (most of the mutations: the parser's hardest job)
        row = rng.randrange(4, len(lines))
        cells = lines[row].split(",")
        cells[rng.randrange(len(cells))] = rng.choice(VALUES)
        lines[row] = ",".join(cells)
    elif what == 4:  # every dz the same value: a file that lifts (or sinks) the whole path
        dz = rng.choice(("3", "0.5", "0.45", "-0.5", "1e308", "0.2", "-0.3"))
        lines[4:] = [",".join(line.split(",")[:3] + [dz]) for line in lines[4:]]
    elif what == 5:
        del lines[k]
    elif what == 6:
        lines.insert(k, lines[rng.randrange(len(lines))])
    elif what == 7:
        lines[k] = lines[k] + "," + rng.choice(VALUES)
    elif what == 8:
        lines[k] = rng.choice(("", "# trajectory: S1-T1", "# controller: lee", "t,dx,dy", "#", "x" * 100_000,
                               "\ufeff# kickflight-correction v1", "t,dz,dy,dx"))
    elif what == 9:  # a time grid shifted by about its tolerance
        row = rng.randrange(4, len(lines))
        cells = lines[row].split(",")
        try:
            cells[0] = repr(float(cells[0]) + rng.choice((1e-6, 2e-5, -1e-5, 1e9)))
        except ValueError:  # an earlier mutation left no number there (a moved header line, a hostile value)
            cells[0] = rng.choice(VALUES)
        lines[row] = ",".join(cells)
    elif what == 10:
        rng.shuffle(lines)
    else:
        lines[:] = lines[: rng.randrange(len(lines))]
    return lines


def _valid_gains(rng: random.Random) -> list[str]:
    pid = [f'"posCtlPid.{k}" = {rng.uniform(1.0, 4.0)!r}' for k in ("xKp", "yKp", "zKp")]
    return ["# fuzz", "[pid]", *pid, "[mellinger]", f'"ctrlMel.kp_xy" = {rng.uniform(0.2, 0.8)!r}']


def _mutate_gains(rng: random.Random, lines: list[str]) -> list[str]:
    k = rng.randrange(len(lines))
    what = rng.randrange(8)
    value_lines = [i for i, line in enumerate(lines) if " = " in line]
    if what <= 2 and value_lines:
        i = rng.choice(value_lines)
        lines[i] = lines[i].split(" = ")[0] + " = " + rng.choice(TOML_VALUES)
    elif what == 3:
        lines.insert(k, rng.choice(('"posCtlPid.xKq" = 1.0', "[brescianini]", "posCtlPid.xKp = 2.0", "[pid.inner]",
                                    '"ctrlMel.kp_xy" = 0.5', "a = " + "[" * 10_000, "[[pid]]", '"x" = "y"')))
    elif what == 4:
        lines.insert(k, lines[rng.randrange(len(lines))])
    elif what == 5:
        del lines[k]
    elif what == 6:
        lines[k] = lines[k][: rng.randrange(len(lines[k]) + 1)]
    else:
        lines[k] = "x" * rng.choice((1, 1000, 100_000))
    return lines


def _encode(rng: random.Random, lines: list[str]) -> bytes:
    data = ("\r\n" if rng.random() < 0.05 else "\n").join(lines).encode("utf-8") + b"\n"
    r = rng.random()
    if r < 0.03:
        data = data[: rng.randrange(len(data) + 1)]
    elif r < 0.06:
        at = rng.randrange(len(data) + 1)
        junk = rng.choice((b"\x00", b"\xff\xfe", b"\xc3", bytes(rng.randrange(256) for _ in range(16))))
        data = data[:at] + junk + data[at:]
    return data


def _fly(plan, profile, gains: dict[str, float] | None = None) -> bool:
    """Fly ``plan`` in-process; return True when the vehicle's true position left the fence."""
    return simulate_plan(plan, profile, CONTROLLER, gains=gains).breaches.fence > 0


def _learned(base, delta: np.ndarray):
    """Return ``base`` (a feedforward Plan) with ``delta`` added, as `build_plan` with a correction builds it.

    The feasible reference does not depend on the correction, and costs 0.8 s a plan: it is solved once.
    """
    cmd = command(base.t, base.feasible.pos, base.model, correction=delta)
    return replace(base, pos=cmd.pos, vel=cmd.vel, acc=cmd.acc, mode=RunMode.LEARNED)


def _one(rng: random.Random, path: Path, t: np.ndarray, base, fly: bool, c: FileCounts) -> FileCounts:
    """Generate, write and take one file; return the counts with its outcome added."""
    is_correction = rng.random() < 0.5
    lines = _valid_correction(rng, t) if is_correction else _valid_gains(rng)
    mutate = _mutate_correction if is_correction else _mutate_gains
    for _ in range(rng.randint(0, 3)):  # a quarter stay valid: they take the fence and flight path
        lines = mutate(rng, lines) if lines else lines
    path.write_bytes(_encode(rng, lines))
    c = replace(c, files=c.files + 1, corrections=c.corrections + is_correction, gains=c.gains + (not is_correction))
    try:
        if is_correction:
            delta = check_fits(read_correction(path), TRIAL, CONTROLLER, t)
            plan = _learned(base, delta)
            if fence_problem(plan, DEFAULT_PROFILE) is None:
                g = guarded_path(plan, DEFAULT_PROFILE)
                inner = np.all((g.pos >= DEFAULT_PROFILE.fence.inner_min) & (g.pos <= DEFAULT_PROFILE.fence.inner_max),
                               axis=1)
                c = replace(c, guarded=c.guarded + 1, guarded_outside=c.guarded_outside + int((~inner).sum()))
                if fly:
                    outside = _fly(plan, DEFAULT_PROFILE)
                    c = replace(c, flights=c.flights + 1, flights_outside=c.flights_outside + outside)
            else:
                return replace(c, refused=c.refused + 1)  # simulate and fly: exit 3 before anything runs
        else:
            gains = load_gains(path)
            if fly:
                gains_of = gains.model_gains(CONTROLLER) if gains is not None else None
                position = replace(base, pos=base.ref, vel=None, acc=None, feasible=None, model=None,
                                   mode=RunMode.POSITION)
                outside = _fly(position, DEFAULT_PROFILE, gains_of)  # fly's default mode, as build_plan has it
                c = replace(c, flights=c.flights + 1, flights_outside=c.flights_outside + outside)
    except KickflightError:
        return replace(c, refused=c.refused + 1)
    except Exception as exc:  # noqa: BLE001 (what the fuzz counts: an internal error of the CLI)
        first = c.first_internal or f"{type(exc).__name__}: {exc}"[:200] + f" ({path.read_bytes()[:120]!r})"
        return replace(c, internal=c.internal + 1, first_internal=first)
    return replace(c, accepted=c.accepted + 1)


def fuzz_files(n: int, seconds: float, fly_every: int, seed: int = 21) -> FileCounts:
    """Generate up to ``n`` hostile files (stopping after ``seconds``); return what became of them."""
    rng = random.Random(seed)
    traj = load_trajectory(TRIAL)
    t = np.asarray(traj.t) - float(traj.t[0])
    base = build_plan(traj, DEFAULT_PROFILE, True, CONTROLLER)  # the response and the feasible reference, once
    c = FileCounts()
    start = time.perf_counter()
    shm = "/dev/shm" if os.path.isdir("/dev/shm") else None  # a RAM disk: 10^5 small files, not the disk's latency
    with tempfile.TemporaryDirectory(prefix="kickflight-fuzz-", dir=shm) as tmp:
        path = Path(tmp) / "input"
        while c.files < n and time.perf_counter() - start < seconds:
            fly = fly_every > 0 and c.files % fly_every == 0
            c = _one(rng, path, t, base, fly, c)
        if path.exists():
            os.unlink(path)
    return replace(c, seconds=time.perf_counter() - start)
