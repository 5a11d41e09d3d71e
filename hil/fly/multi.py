"""`hil fly --session FILE`: several vehicles in one session, one start, one stop, and the separation guard.

Each vehicle is today's single-vehicle `hil fly` (``hil.fly.flight.fly``: its own children, link, session,
run directory OUT/NAME/) run in a thread of its own, with a ``Member`` of one ``Fleet`` as its
``hil.session.fleet.Fleet``:

1. everything is validated and checked first, in this thread (bad input exit 2, a refused vehicle or a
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

import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, TextIO

from firmware_model.wire.frames import Vec3
from firmware_model.wire.ports import MAX_INSTANCE
from firmware_model.wire.vehicle_url import parse_vehicle
from hil.batch.fleet_check import SessionCheck, check_session
from hil.fly.flight import FlyOptions, FlyResult, fly
from hil.fly.flight import _prepare as prepare
from hil.inputs.session_file import SessionFile, VehicleEntry
from hil.session.landing import Interrupts
from safety.separation import held_point, nearest
from trajectories.errors import InputError, KickflightError
from trajectories.files import prepare_output_dir

SETTLE_WAIT_S = 90.0  # host s: the first vehicle settled waits this long for the last one, then all land
START_LEAD_S = 0.1  # host s between the last vehicle settling and the common start (every thread hears it)
SESSION_JSON = "session.json"
SUMMARY_MD = "summary.md"


class Prefixed:
    """A text stream that writes each line as ``[NAME] line`` on ``target`` (one lock for all vehicles)."""

    lock = threading.Lock()

    def __init__(self, name: str, target: TextIO) -> None:
        self.name = name
        self.target = target

    def isatty(self) -> bool:
        """False: a session's vehicles print plain lines, never a redrawn bar."""
        return False

    def write(self, text: str) -> int:
        """Write ``text``, each line prefixed."""
        lines = [ln for ln in text.split("\n") if ln]
        with self.lock:
            for ln in lines:
                self.target.write(f"[{self.name}] {ln}\n")
        return len(text)

    def flush(self) -> None:
        """Flush the target."""
        with self.lock:
            self.target.flush()


@dataclass
class Hold:
    """One vehicle's separation holds."""

    episodes: int = 0
    setpoints: int = 0  # setpoints replaced by the last safe one
    holding: bool = False


class Member:
    """One vehicle's view of the fleet (a ``hil.session.fleet.Fleet``); called from that vehicle's thread."""

    def __init__(self, fleet: "Fleet", name: str, stream: TextIO) -> None:
        self.fleet = fleet
        self.name = name
        self.interrupts = Interrupts()
        self.stream = Prefixed(name, stream)
        self.where: Callable[[], Vec3 | None] = lambda: None
        self.setpoint: Vec3 | None = None  # the last one sent, lab m
        self.last_safe: Vec3 | None = None
        self.hold = Hold()
        self.first_replay_wall: float | None = None
        self.last_replay_wall: float | None = None

    def position(self, where: Callable[[], Vec3 | None]) -> None:
        """Register how to read this vehicle's measured position."""
        self.where = where

    def stop_reason(self) -> str | None:
        """Return why another vehicle's stop brings this one down, or None."""
        return self.fleet.stop_reason(self.name)

    def left(self, reason: str) -> None:
        """This vehicle's session stopped early."""
        self.fleet.leave(self.name, reason)

    def settled(self) -> None:
        """This vehicle hovers at its start."""
        self.fleet.settle(self.name)

    def start_wall(self) -> float | None:
        """Return the common start (host monotonic s) once every vehicle settled."""
        return self.fleet.start_wall()

    def separate(self, point: Vec3) -> Vec3:
        """Return ``point``, or the last safe point when it would come within min_m of another vehicle."""
        p = (float(point[0]), float(point[1]), float(point[2]))
        others = self.fleet.others(self.name)
        held = held_point(p, self.last_safe, others, self.fleet.min_m)
        if held is None:
            self.last_safe = p
            if self.hold.holding:
                self.hold.holding = False
                self.stream.write(f"fly: separation: {self.name} released after {self.hold.setpoints} held "
                                  f"setpoints in all\n")
            return point
        self.hold.setpoints += 1
        if not self.hold.holding:
            self.hold.holding = True
            self.hold.episodes += 1
            self.stream.write(f"fly: separation: {self.name} holds its last safe setpoint: the next one would be "
                              f"{nearest(p, others):.3f} m from another vehicle (min_m {self.fleet.min_m:g} m)\n")
        return held

    def sent(self, pos: Vec3, k: int | None = None) -> None:
        """Record the setpoint just sent (``k``: its replay index, None outside the replay)."""
        self.setpoint = (float(pos[0]), float(pos[1]), float(pos[2]))
        if k is not None:
            now = time.monotonic()
            if k == 0:
                self.first_replay_wall = now
            self.last_replay_wall = now
        self.fleet.observe(self.name)


class Fleet:
    """The vehicles of one session: the board of their setpoints and positions, the barrier, the one stop."""

    def __init__(self, names: list[str], min_m: float, stream: TextIO = sys.stderr,
                 settle_wait_s: float = SETTLE_WAIT_S) -> None:
        self.min_m = min_m
        self.members = {n: Member(self, n, stream) for n in names}
        self.settle_wait_s = settle_wait_s
        self._lock = threading.Lock()
        self._stopped: tuple[str, str] | None = None  # (vehicle, reason) of the first that stopped early
        self._settled: dict[str, float] = {}  # name -> host s
        self._start: float | None = None
        self.closest: tuple[float, str, str] | None = None  # (m, a, b): the least measured separation seen

    def stop_reason(self, name: str) -> str | None:
        """Return why ``name`` must land because another vehicle stopped, or None."""
        s = self._stopped
        if s is None or s[0] == name:
            return None
        return f"vehicle {s[0]} stopped ({s[1]}): every vehicle lands"

    def leave(self, name: str, reason: str) -> None:
        """Record that ``name`` stopped early (the first one names the session's stop)."""
        with self._lock:
            if self._stopped is None:
                self._stopped = (name, reason)

    def settle(self, name: str) -> None:
        """Record that ``name`` settled; the last one fixes the common start."""
        with self._lock:
            self._settled.setdefault(name, time.monotonic())
            if len(self._settled) == len(self.members) and self._start is None:
                self._start = time.monotonic() + START_LEAD_S

    def start_wall(self) -> float | None:
        """Return the common start, or None while waiting (the wait past ``settle_wait_s`` stops the session)."""
        with self._lock:
            if self._start is None and self._settled and self._stopped is None:
                first = min(self._settled.values())
                if time.monotonic() - first > self.settle_wait_s:
                    late = sorted(set(self.members) - set(self._settled))
                    self._stopped = (late[0], f"not settled {self.settle_wait_s:g} s after the first vehicle")
            return self._start

    def others(self, name: str) -> list[Vec3 | None]:
        """Return every other vehicle's latest setpoint and measured position (None: unknown)."""
        out: list[Vec3 | None] = []
        for n, m in self.members.items():
            if n != name:
                out += [m.setpoint, m.where()]
        return out

    def observe(self, name: str) -> None:
        """Update the least measured separation between ``name`` and the others."""
        here = self.members[name].where()
        if here is None:
            return
        for n, m in self.members.items():
            there = m.where() if n != name else None
            if there is not None:
                d = nearest(here, [there])
                with self._lock:
                    if self.closest is None or d < self.closest[0]:
                        self.closest = (d, name, n)

    def interrupt(self, signame: str) -> None:
        """Pass a Ctrl-C / SIGTERM to every vehicle's session."""
        for m in self.members.values():
            m.interrupts.request(signame)

    @property
    def stopped(self) -> tuple[str, str] | None:
        """Return (vehicle, reason) of the first vehicle that stopped early, or None."""
        return self._stopped


@dataclass
class Flown:
    """What one vehicle's thread produced."""

    entry: VehicleEntry
    opts: FlyOptions
    result: FlyResult | None = None
    error: str | None = None  # the error that ended it before a run directory existed
    extra: dict[str, Any] = field(default_factory=dict)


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
                signing_key: str | None = None, stream: TextIO = sys.stderr) -> tuple[dict[str, Any], list[Flown]]:
    """Fly every vehicle of ``session``; return (session.json's document, each vehicle's Flown)."""
    check = check_session(session, simulate=False)  # exit 3 before anything starts
    opts = vehicle_options(session, out, speed=speed, instance=instance, mocap=mocap, signing_key=signing_key)
    flown = [Flown(e, _spawn_under_start(o)) for e, o in zip(session.vehicles, opts, strict=True)]
    prepare_output_dir(out, "--out")
    fleet = Fleet([e.name for e in session.vehicles], session.min_separation_m, stream)
    threads = [threading.Thread(target=_fly_one, args=(f, fleet), name=f"fly-{f.entry.name}", daemon=True)
               for f in flown]
    old = _forward_signals(fleet)
    try:
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():
                t.join(0.2)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    doc = session_doc(session, check, fleet, flown, speed)
    (out / SESSION_JSON).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    (out / SUMMARY_MD).write_text(summary_md(doc), encoding="utf-8")
    return doc, flown


def _spawn_under_start(o: FlyOptions) -> FlyOptions:
    """Return ``o`` validated (its bad input exit 2, its refusal exit 3, before any vehicle starts), an emulated
    vehicle booting under its start point (vehicles side by side, not stacked)."""
    plan = prepare(o)[3]
    if not o.emulated:
        return o
    return replace(o, start_xy=(float(plan.start[0]), float(plan.start[1])))


def _fly_one(f: Flown, fleet: Fleet) -> None:
    member = fleet.members[f.entry.name]
    try:
        f.result = fly(f.opts, fleet=member)
        if not f.result.outcome.completed:
            fleet.leave(f.entry.name, f.result.outcome.reason or "aborted")
    except KickflightError as exc:  # before its run directory existed (a busy port, a child that never started)
        f.error = str(exc)
        fleet.leave(f.entry.name, f.error)
    except Exception as exc:  # a bug of ours: the others must still land
        f.error = f"internal error: {type(exc).__name__}: {exc}"
        fleet.leave(f.entry.name, f.error)
        raise


def _forward_signals(fleet: Fleet) -> dict[int, Any]:
    """SIGINT/SIGTERM -> every vehicle's interrupts; return the old handlers."""
    old: dict[int, Any] = {}

    def handle(signum: int, frame: Any) -> None:  # noqa: ARG001 (signal handler signature)
        fleet.interrupt(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handle)
        except ValueError:  # not the main thread
            pass
    return old


def _vehicle_doc(f: Flown, fleet: Fleet) -> dict[str, Any]:
    m = fleet.members[f.entry.name]
    d: dict[str, Any] = {"vehicle": f.entry.vehicle, "trajectory": f.entry.trajectory,
                         "controller": str(f.entry.controller), "offset": list(f.entry.offset),
                         "instance": f.opts.instance if f.opts.emulated else None,
                         "mocap_body": f.entry.mocap_body or (f"cf{1 + f.opts.instance}" if f.opts.emulated else None),
                         "directory": f.opts.out,
                         "separation_holds": {"episodes": m.hold.episodes, "setpoints": m.hold.setpoints}}
    if f.result is None:
        return d | {"result": "error", "reason": f.error}
    met, out = f.result.metrics, f.result.outcome
    fly_doc = met.extra.get("fly") or {}
    return d | {"result": fly_doc.get("result"), "reason": out.reason, "landed": out.landed,
                "mse": met.mse, "dtw": met.dtw, "lag_s": met.lag_s, "samples": met.samples,
                "setpoint_rate_hz": met.setpoint_rate_hz, "send_jitter_ms": met.send_jitter_ms,
                "failsafe": met.safety.get("failsafe")}


def _spread_ms(walls: list[float | None]) -> float | None:
    """Return max - min of host instants (ms), or None when one vehicle never got there."""
    known = [w for w in walls if w is not None]
    return round((max(known) - min(known)) * 1000.0, 3) if known and len(known) == len(walls) else None


def session_doc(session: SessionFile, check: SessionCheck, fleet: Fleet, flown: list[Flown],
                speed: float) -> dict[str, Any]:
    """Return session.json's document."""
    firsts = [fleet.members[f.entry.name].first_replay_wall for f in flown]
    lasts = [fleet.members[f.entry.name].last_replay_wall for f in flown]
    stopped = fleet.stopped
    closest = fleet.closest
    return {
        "session": session.source, "speed": speed,
        "result": "completed" if all(f.result is not None and f.result.outcome.completed for f in flown)
        else "aborted",
        "stopped_by": None if stopped is None else {"vehicle": stopped[0], "reason": stopped[1]},
        "start": {"replay_start_spread_ms": _spread_ms(firsts), "replay_end_spread_ms": _spread_ms(lasts)},
        "separation": {"min_m": session.min_separation_m, "check": check.as_dict(),
                       "min_seen_m": None if closest is None else round(closest[0], 4),
                       "min_seen_pair": None if closest is None else sorted(closest[1:])},
        "vehicles": {f.entry.name: _vehicle_doc(f, fleet) for f in flown},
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
                     f"{v['separation_holds']['episodes']} |")
    lines += ["", f"Replays started within {f(st['replay_start_spread_ms'])} ms of each other (host clock) and "
              f"ended within {f(st['replay_end_spread_ms'])} ms.",
              f"Separation: min_m {sep['min_m']:g} m; least seen between measured positions "
              f"{f(sep['min_seen_m'])} m ({' / '.join(sep['min_seen_pair'] or [])}).", ""]
    return "\n".join(lines)

