"""`hil fly --session FILE`: several vehicles in one session, one start, one stop, and the separation guard.

Each vehicle is today's single-vehicle `hil fly` (``hil.fly.flight.fly``: its own children, link, session,
run directory OUT/NAME/) run in a process of its own (spawned: its own GIL, so one vehicle's setpoints never
wait for another's), with a ``Member`` of one ``Board`` (shared memory) as its ``hil.session.fleet.Fleet``:

1. everything is validated and checked first, in this process (bad input exit 2, a refused vehicle or a
   pair whose references come closer than ``[separation] min_m`` exit 3), before any vehicle starts;
2. every vehicle connects, arms, takes off and settles; the first that settles waits for the others
   (streaming its start point) for at most ``SETTLE_WAIT_S``; once all settled, every replay starts at one
   host instant, ``START_LEAD_S`` ahead (each session turns it into its own vehicle's clock);
3. one failsafe lands all: a session that stops early tells the fleet, every other one lands (a
   ``fleet`` failsafe in its metrics.json); Ctrl-C reaches every session (a second one disarms all);
4. at runtime, a setpoint closer than ``min_m`` to another vehicle's latest position or setpoint is not
   flown: that vehicle keeps its last safe setpoint until the way is clear, said once per episode;
5. OUT/session.json and OUT/summary.md: per vehicle its result and scores, the common start's spread, and
   the least separation seen between measured positions.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import signal
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, TextIO

from firmware_model.wire.frames import Vec3
from firmware_model.wire.ports import MAX_INSTANCE
from firmware_model.wire.vehicle_url import parse_vehicle
from hil.batch.fleet_check import SessionCheck, check_session
from hil.fly.flight import FlyOptions, fly
from hil.fly.flight import _prepare as prepare
from hil.inputs.session_file import SessionFile, VehicleEntry
from hil.rundir.session_plot import write_session_plot
from hil.session.landing import Interrupts
from safety.separation import held_point, nearest
from trajectories.errors import InputError, KickflightError
from trajectories.files import prepare_output_dir

SETTLE_WAIT_S = 90.0  # host s: the first vehicle settled waits this long for the last one, then all land
START_LEAD_S = 0.1  # host s between the last vehicle settling and the common start (every thread hears it)
SESSION_JSON = "session.json"
SUMMARY_MD = "summary.md"


class Prefixed:
    """A text stream that writes each line as ``[NAME] line`` on ``target``, each write one system call."""

    def __init__(self, name: str, target: TextIO) -> None:
        self.name = name
        self.target = target

    def isatty(self) -> bool:
        """False: a session's vehicles print plain lines, never a redrawn bar."""
        return False

    def write(self, text: str) -> int:
        """Write ``text``, each line prefixed, and flush (lines of several processes never interleave)."""
        lines = [ln for ln in text.split("\n") if ln]
        if lines:
            self.target.write("".join(f"[{self.name}] {ln}\n" for ln in lines))
            self.target.flush()
        return len(text)

    def flush(self) -> None:
        """Flush the target."""
        self.target.flush()


@dataclass
class Hold:
    """One vehicle's separation holds."""

    episodes: int = 0
    setpoints: int = 0  # setpoints replaced by the last safe one
    holding: bool = False


REASON_BYTES = 600  # the first stop's reason, UTF-8, in shared memory


class Board:
    """What the vehicles' processes share (shared memory, one lock): every vehicle's latest setpoint and
    measured position (lab m; NaN unknown), when each settled, the common start, and the first stop."""

    def __init__(self, names: list[str], min_m: float, settle_wait_s: float = SETTLE_WAIT_S) -> None:
        ctx = multiprocessing.get_context("spawn")
        n = len(names)
        self.names = list(names)
        self.min_m = min_m
        self.settle_wait_s = settle_wait_s
        self.lock = ctx.Lock()
        self.points = ctx.Array("d", [math.nan] * (6 * n), lock=False)  # per vehicle: setpoint xyz, position xyz
        self.settled = ctx.Array("d", [math.nan] * n, lock=False)  # host monotonic s (system-wide on Linux)
        self.start = ctx.Value("d", math.nan, lock=False)
        self.stopped_by = ctx.Value("i", -1, lock=False)
        self.reason = ctx.Array("c", REASON_BYTES, lock=False)

    def stopped(self) -> tuple[str, str] | None:
        """Return (vehicle, reason) of the first vehicle that stopped early, or None."""
        with self.lock:
            i = self.stopped_by.value
            return None if i < 0 else (self.names[i], self.reason.value.decode("utf-8", "replace"))

    def leave(self, i: int, reason: str) -> None:
        """Record that vehicle ``i`` stopped early (the first one names the session's stop)."""
        with self.lock:
            if self.stopped_by.value < 0:
                self.stopped_by.value = i
                self.reason.value = reason.encode("utf-8")[:REASON_BYTES - 1]

    def put(self, i: int, slot: int, p: Vec3 | None) -> None:
        """Write vehicle ``i``'s setpoint (slot 0) or position (slot 1)."""
        base = 6 * i + 3 * slot
        v = (math.nan,) * 3 if p is None else p
        with self.lock:
            self.points[base:base + 3] = [float(v[0]), float(v[1]), float(v[2])]

    def others(self, i: int) -> list[Vec3 | None]:
        """Return every other vehicle's latest setpoint and position (None: unknown)."""
        with self.lock:
            flat = list(self.points)
        out: list[Vec3 | None] = []
        for j in range(len(self.names)):
            if j != i:
                for b in (6 * j, 6 * j + 3):
                    x, y, z = flat[b:b + 3]
                    out.append(None if math.isnan(x) else (x, y, z))
        return out


class Member:
    """One vehicle's view of the fleet (a ``hil.session.fleet.Fleet``), in that vehicle's process."""

    def __init__(self, board: Board, index: int, stream: TextIO) -> None:
        self.board = board
        self.index = index
        self.name = board.names[index]
        self.interrupts = Interrupts()
        self.stream = Prefixed(self.name, stream)
        self.where: Callable[[], Vec3 | None] = lambda: None
        self.last_safe: Vec3 | None = None
        self.hold = Hold()
        self.first_replay_wall: float | None = None
        self.last_replay_wall: float | None = None
        self.closest: tuple[float, str] | None = None  # (m, other): least measured distance to another vehicle

    def position(self, where: Callable[[], Vec3 | None]) -> None:
        """Register how to read this vehicle's measured position."""
        self.where = where

    def stop_reason(self) -> str | None:
        """Return why another vehicle's stop brings this one down, or None."""
        s = self.board.stopped()
        if s is None or s[0] == self.name:
            return None
        return f"vehicle {s[0]} stopped ({s[1]}): every vehicle lands"

    def left(self, reason: str) -> None:
        """This vehicle's session stopped early."""
        self.board.leave(self.index, reason)

    def settled(self) -> None:
        """This vehicle hovers at its start; the last one to settle fixes the common start."""
        b = self.board
        with b.lock:
            if math.isnan(b.settled[self.index]):
                b.settled[self.index] = time.monotonic()
            if not any(math.isnan(v) for v in b.settled) and math.isnan(b.start.value):
                b.start.value = time.monotonic() + START_LEAD_S

    def start_wall(self) -> float | None:
        """Return the common start (host monotonic s), or None while waiting (past settle_wait_s: a stop)."""
        b = self.board
        with b.lock:
            start = b.start.value
            known = [v for v in b.settled if not math.isnan(v)]
            late = [n for n, v in zip(b.names, b.settled, strict=True) if math.isnan(v)]
        if not math.isnan(start):
            return start
        if known and time.monotonic() - min(known) > b.settle_wait_s:
            b.leave(b.names.index(late[0]), f"not settled {b.settle_wait_s:g} s after the first vehicle")
        return None

    def separate(self, point: Vec3) -> Vec3:
        """Return ``point``, or the last safe point when it would come within min_m of another vehicle."""
        p = (float(point[0]), float(point[1]), float(point[2]))
        others = self.board.others(self.index)
        min_m = self.board.min_m
        held = held_point(p, self.last_safe, others, min_m)
        if held is None:
            self.last_safe = p
            if self.hold.holding:
                self.hold.holding = False
                self.stream.write(f"fly: separation: {self.name} released ({self.hold.setpoints} setpoints held "
                                  f"in all)\n")
            return point
        self.hold.setpoints += 1
        if not self.hold.holding:
            self.hold.holding = True
            self.hold.episodes += 1
            self.stream.write(f"fly: separation: {self.name} holds its last safe setpoint: the next one would be "
                              f"{nearest(p, others):.3f} m from another vehicle (min_m {min_m:g} m)\n")
        return held

    def sent(self, pos: Vec3, k: int | None = None) -> None:
        """Record the setpoint just sent (``k``: its replay index, None outside the replay) and where we are."""
        if k is not None:
            now = time.monotonic()
            if k == 0:
                self.first_replay_wall = now
            self.last_replay_wall = now
        here = self.where()
        self.board.put(self.index, 0, (float(pos[0]), float(pos[1]), float(pos[2])))
        self.board.put(self.index, 1, here)
        if here is None:
            return
        with self.board.lock:
            flat = list(self.board.points)
        for j, name in enumerate(self.board.names):
            x, y, z = flat[6 * j + 3:6 * j + 6]
            if j != self.index and not math.isnan(x):
                d = math.dist(here, (x, y, z))
                if self.closest is None or d < self.closest[0]:
                    self.closest = (d, name)

    def report(self) -> dict[str, Any]:
        """Return what the parent needs of this member after the flight (picklable)."""
        return {"holds": {"episodes": self.hold.episodes, "setpoints": self.hold.setpoints},
                "first_replay_wall": self.first_replay_wall, "last_replay_wall": self.last_replay_wall,
                "closest": self.closest}


class Fleet:
    """The vehicles of one session on one board; ``members`` in this process (the unit tests', and the names)."""

    def __init__(self, names: list[str], min_m: float, stream: TextIO = sys.stderr,
                 settle_wait_s: float = SETTLE_WAIT_S) -> None:
        self.board = Board(names, min_m, settle_wait_s)
        self.members = {n: Member(self.board, i, stream) for i, n in enumerate(names)}

    @property
    def stopped(self) -> tuple[str, str] | None:
        """Return (vehicle, reason) of the first vehicle that stopped early, or None."""
        return self.board.stopped()

    @property
    def closest(self) -> tuple[float, str, str] | None:
        """Return (m, a, b): the least measured separation any member saw, or None."""
        seen = [(m.closest[0], m.name, m.closest[1]) for m in self.members.values() if m.closest is not None]
        return min(seen) if seen else None


@dataclass
class Flown:
    """What one vehicle's process produced."""

    entry: VehicleEntry
    opts: FlyOptions
    report: dict[str, Any] = field(default_factory=dict)  # Member.report, plus result/error
    metrics: dict[str, Any] | None = None  # its metrics.json


def vehicle_options(session: SessionFile, out: Path, *, speed: float, instance: int, mocap: Any,
                    signing_key: str | None) -> list[FlyOptions]:
    """Return each vehicle's FlyOptions: instances allocated from ``instance`` on for those fly starts."""
    opts = []
    taken = {e.instance for e in session.vehicles if e.instance is not None}
    n = instance
    for e in session.vehicles:
        target = parse_vehicle(e.vehicle, f"{session.source}: [vehicles.{e.name}] vehicle")
        inst = 0
        if target.starts_children:
            if e.instance is not None:
                inst = e.instance
            else:
                while n in taken:
                    n += 1
                if n > MAX_INSTANCE:
                    raise InputError(f"{session.source}: [vehicles.{e.name}]: no emulated instance left "
                                     f"(from --instance {instance} on, {MAX_INSTANCE} at most)")
                inst = n
                taken.add(n)
            body = f"cf{1 + inst}"
            if e.mocap_body is not None and e.mocap_body != body:
                raise InputError(f"{session.source}: [vehicles.{e.name}] mocap_body: {e.mocap_body!r}: an emulated "
                                 f"vehicle of instance {inst} is body {body!r}")
        opts.append(FlyOptions(traj=e.trajectory, vehicle=e.vehicle, controller=e.controller, profile=e.profile,
                               speed=speed, instance=inst, mocap=mocap, out=str(out / e.name),
                               signing_key=signing_key, offset=e.offset, start_xy=None))
    used = [o.instance for o in opts if o.emulated]
    if len(set(used)) != len(used):
        dup = next(i for i in used if used.count(i) > 1)
        raise InputError(f"{session.source}: instance {dup}: given to two vehicles (each needs its own ports)")
    return opts


def fly_session(session: SessionFile, out: Path, *, speed: float = 1.0, instance: int = 0, mocap: Any = "internal",
                signing_key: str | None = None) -> tuple[dict[str, Any], list[Flown]]:
    """Fly every vehicle of ``session``, each in a process of its own; return (session.json's document, each
    vehicle's Flown)."""
    check = check_session(session, simulate=False)  # exit 3 before anything starts
    opts = vehicle_options(session, out, speed=speed, instance=instance, mocap=mocap, signing_key=signing_key)
    flown = [Flown(e, _spawn_under_start(o)) for e, o in zip(session.vehicles, opts, strict=True)]
    prepare_output_dir(out, "--out")
    board = Board([e.name for e in session.vehicles], session.min_separation_m)
    ctx = multiprocessing.get_context("spawn")  # no thread of ours is forked
    results = ctx.Queue()
    procs = [ctx.Process(target=_vehicle_process, args=(board, i, f.opts, results), name=f"fly-{f.entry.name}")
             for i, f in enumerate(flown)]
    old = _forward_signals(procs)
    try:
        for p in procs:
            p.start()
        _wait(procs, board, results, flown)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    for f in flown:
        path = Path(f.opts.out or "") / "metrics.json"
        f.metrics = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None
    doc = session_doc(session, check, board, flown, speed)
    (out / SESSION_JSON).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    (out / SUMMARY_MD).write_text(summary_md(doc), encoding="utf-8")
    write_session_plot(out, [f.entry.name for f in flown], session.min_separation_m,
                       f"{session.source}: {len(flown)} vehicles, {doc['result']}")
    return doc, flown


def _wait(procs: list[Any], board: Board, results: Any, flown: list[Flown]) -> None:
    """Collect every vehicle process's report; one that dies without one stops the session."""
    import queue

    pending = set(range(len(procs)))
    while pending:
        try:
            i, report = results.get(timeout=0.2)
            flown[i].report = report
            pending.discard(i)
            continue
        except queue.Empty:
            pass
        for i in sorted(pending):
            code = procs[i].exitcode
            if code is not None and results.empty():
                why = f"its host process exited with code {code} without a result"
                flown[i].report = {"result": "error", "error": why}
                board.leave(i, why)
                pending.discard(i)
    for p in procs:
        p.join()


def _vehicle_process(board: Board, i: int, opts: FlyOptions, results: Any) -> None:
    """One vehicle's `hil fly`, in a process of its own (its own GIL: its setpoints are not late for another's)."""
    import ctypes
    import os

    os.setpgid(0, 0)  # a terminal's Ctrl-C reaches the parent only, which passes it on once
    try:
        ctypes.CDLL(None).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG: the parent killed, this one lands
    except (OSError, AttributeError):
        pass
    member = Member(board, i, sys.stderr)
    report: dict[str, Any] = {}
    try:
        result = fly(opts, fleet=member)
        Prefixed(member.name, sys.stdout).write(result.summary + "\n")
        out = result.outcome
        report = {"result": "completed" if out.completed else ("aborted" if out.armed else "not started"),
                  "reason": out.reason, "landed": out.landed}
        if not out.completed:
            member.left(out.reason or "aborted")
    except KickflightError as exc:  # before its run directory existed (a busy port, a child that never started)
        report = {"result": "error", "error": str(exc)}
        member.left(str(exc))
        member.stream.write(f"error: {exc}\n")
    except BaseException as exc:  # a bug of ours (or an interrupt before the session): the others must land
        report = {"result": "error", "error": f"internal error: {type(exc).__name__}: {exc}"}
        member.left(report["error"])
        raise
    finally:
        results.put((i, {**member.report(), **report}))


def _forward_signals(procs: list[Any]) -> dict[int, Any]:
    """SIGINT/SIGTERM of the session -> every vehicle's process (each lands; a second one disarms)."""
    import os

    old: dict[int, Any] = {}

    def handle(signum: int, frame: Any) -> None:  # noqa: ARG001 (signal handler signature)
        for p in procs:
            if p.pid is not None and p.exitcode is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handle)
        except ValueError:  # not the main thread
            pass
    return old


def _spawn_under_start(o: FlyOptions) -> FlyOptions:
    """Return ``o`` validated (its bad input exit 2, its refusal exit 3, before any vehicle starts), an emulated
    vehicle booting under its start point (vehicles side by side, not stacked)."""
    plan = prepare(o)[3]
    if not o.emulated:
        return o
    return replace(o, start_xy=(float(plan.start[0]), float(plan.start[1])))


def _vehicle_doc(f: Flown) -> dict[str, Any]:
    r, m = f.report, f.metrics or {}
    fly_doc = m.get("fly") or {}
    return {"vehicle": f.entry.vehicle, "trajectory": f.entry.trajectory, "controller": str(f.entry.controller),
            "offset": list(f.entry.offset), "instance": f.opts.instance if f.opts.emulated else None,
            "mocap_body": f.entry.mocap_body or (f"cf{1 + f.opts.instance}" if f.opts.emulated else None),
            "directory": f.opts.out, "result": r.get("result", "error"), "reason": r.get("reason", r.get("error")),
            "landed": fly_doc.get("landed"), "separation_holds": r.get("holds"),
            "mse": m.get("mse"), "dtw": m.get("dtw"), "lag_s": m.get("lag_s"), "samples": m.get("samples"),
            "setpoint_rate_hz": m.get("setpoint_rate_hz"), "send_jitter_ms": m.get("send_jitter_ms"),
            "failsafe": (m.get("safety") or {}).get("failsafe")}


def _spread_ms(walls: list[float | None]) -> float | None:
    """Return max - min of host instants (ms), or None when one vehicle never got there."""
    known = [w for w in walls if w is not None]
    return round((max(known) - min(known)) * 1000.0, 3) if known and len(known) == len(walls) else None


def session_doc(session: SessionFile, check: SessionCheck, board: Board, flown: list[Flown],
                speed: float) -> dict[str, Any]:
    """Return session.json's document."""
    stopped = board.stopped()
    seen = [(f.report["closest"][0], sorted([f.entry.name, f.report["closest"][1]])) for f in flown
            if f.report.get("closest")]
    closest = min(seen) if seen else None
    return {
        "session": session.source, "speed": speed,
        "result": "completed" if all(f.report.get("result") == "completed" for f in flown) else "aborted",
        "stopped_by": None if stopped is None else {"vehicle": stopped[0], "reason": stopped[1]},
        "start": {"replay_start_spread_ms": _spread_ms([f.report.get("first_replay_wall") for f in flown]),
                  "replay_end_spread_ms": _spread_ms([f.report.get("last_replay_wall") for f in flown])},
        "separation": {"min_m": session.min_separation_m, "check": check.as_dict(),
                       "min_seen_m": None if closest is None else round(closest[0], 4),
                       "min_seen_pair": None if closest is None else closest[1]},
        "vehicles": {f.entry.name: _vehicle_doc(f) for f in flown},
    }


def summary_md(doc: dict[str, Any]) -> str:
    """Return summary.md: one row per vehicle, the start and the separation."""
    def f(v: Any, scale: float = 1.0) -> str:
        return "n/a" if v is None else f"{v * scale:.3f}"

    sep, st = doc["separation"], doc["start"]
    lines = [f"# Session {doc['session']}: {doc['result']}", ""]
    if doc["stopped_by"]:
        lines += [f"Stopped by vehicle {doc['stopped_by']['vehicle']}: {doc['stopped_by']['reason']}", ""]
    lines += ["| vehicle | trajectory | result | MSE x [1e-3 m²] | MSE z [1e-3 m²] | rate [Hz] | lateness p99 [ms] "
              "| holds |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for name, v in doc["vehicles"].items():
        mse = v.get("mse") or {}
        j = v.get("send_jitter_ms") or {}
        lines.append(f"| {name} | {v['trajectory']} | {v['result']} | {f(mse.get('x'), 1e3)} | "
                     f"{f(mse.get('z'), 1e3)} | {f(v.get('setpoint_rate_hz'))} | {f(j.get('p99'))} | "
                     f"{(v['separation_holds'] or {}).get('episodes', 'n/a')} |")
    lines += ["", f"Replays started within {f(st['replay_start_spread_ms'])} ms of each other (host clock) and "
              f"ended within {f(st['replay_end_spread_ms'])} ms.",
              f"Separation: min_m {sep['min_m']:g} m; least seen between measured positions "
              f"{f(sep['min_seen_m'])} m ({' / '.join(sep['min_seen_pair'] or [])}).", ""]
    return "\n".join(lines)

