"""Several vehicles in one `hil fly --session`: tracking beside each vehicle flown alone, the separation study,
and the setpoint timing of four vehicles.

1. **Pair**: S2-T4 mirrored, two emulated vehicles 30 cm apart (offsets y = +-0.15 m) in one session, beside
   each flown alone (a session of one, the same offset, the same code path) in the same run: per-vehicle
   MSE ratio pair / alone (target within 5 %), at --speed 5 (lockstep: a busy machine slows the flight
   instead of changing it).
2. **Separation study**: 1,000 randomised pairings of the bundled trials (two trials, their start points
   apart by dx within +-0.6 m and a lateral dy within 0-0.5 m: side by side, or in one plane kicking towards
   each other), checked as `hil check --session` checks a pair: the placed
   references and the positions the in-process emulator predicts (each trial simulated once at the lab
   origin, pid, and translated: the vehicle's dynamics do not depend on where it flies). Counted: pairings
   refused, and the least predicted separation among those admitted (target: never below min_m).
3. **Four vehicles** at real time (--speed 1), S3-T3 at y = -0.45..0.45 m: setpoint rate per vehicle and send
   lateness p99 (targets 30 Hz, < 1 ms), beside one vehicle flown alone the same way (the baseline).

    python -m bench multi [--quick]     # --quick: 200 pairings, no flights
"""

from __future__ import annotations

import random
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from bench import target
from hil.inputs.session_file import SessionFile, VehicleEntry
from hil.testing import held_instance
from safety.separation import closest, first_breach

HAND_INSTANCES = tuple(range(30, 40))  # instances for runs by hand (the suite uses 11-39 through its locks too)
MIN_M = 0.2  # m, [separation] min_m of every session here
PAIRINGS = 1000
SEED = 25


def _session(entries: list[tuple[str, str, float]], instances: list[int]) -> SessionFile:
    return SessionFile("bench", MIN_M, tuple(VehicleEntry(name=n, vehicle="emulated", trajectory=t,
                                                          offset=(0.0, y, 0.0), instance=i)
                                             for (n, t, y), i in zip(entries, instances, strict=True)))


def _fly(entries: list[tuple[str, str, float]], speed: float) -> dict:
    from hil.fly.multi import fly_session

    with ExitStack() as stack, tempfile.TemporaryDirectory(prefix="bench-multi-") as tmp:
        ns = [stack.enter_context(held_instance(HAND_INSTANCES)) for _ in entries]
        start = time.perf_counter()
        doc, _ = fly_session(_session(entries, ns), Path(tmp) / "run", speed=speed)
        doc["wall_s"] = time.perf_counter() - start
        return doc


def pair(speed: float) -> None:
    """Print the pair table: MSE per vehicle, flown alone and in the pair."""
    alone = {n: _fly([(n, "S2-T4", y)], speed)["vehicles"][n] for n, y in (("left", 0.15), ("right", -0.15))}
    both = _fly([("left", "S2-T4", 0.15), ("right", "S2-T4", -0.15)], speed)
    print(f"S2-T4 mirrored 30 cm apart, --speed {speed:g}; MSE in 1e-3 m^2 (alone -> pair)")
    worst = 0.0
    for n in ("left", "right"):
        a, p = alone[n]["mse"], both["vehicles"][n]["mse"]
        ratios = [p[ax] / a[ax] for ax in ("x", "z")]
        worst = max(worst, *(abs(r - 1.0) for r in ratios))
        print(f"  {n:<6} x {a['x'] * 1e3:.3f} -> {p['x'] * 1e3:.3f} ({ratios[0]:.3f})   "
              f"z {a['z'] * 1e3:.3f} -> {p['z'] * 1e3:.3f} ({ratios[1]:.3f})")
    print(f"  pair: replays started within {both['start']['replay_start_spread_ms']} ms (host clock), least "
          f"separation seen {both['separation']['min_seen_m']} m, {both['wall_s']:.1f} s wall")
    target("pair vs alone: worst per-vehicle MSE change (fraction)", worst, 0.05, higher_is_better=False)


def _simulated() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Return trial id -> (t, reference (N, 3), predicted (N, 3)) at the default placement, pid."""
    from hil.batch.simulate import simulate_plan
    from hil.replay.plan import build_plan
    from safety.profile import DEFAULT_PROFILE
    from trajectories import load_trajectory
    from trajectories.dataset import bundled_ids

    out = {}
    for tid in bundled_ids():
        plan = build_plan(load_trajectory(tid), DEFAULT_PROFILE, False)
        flown = simulate_plan(plan, DEFAULT_PROFILE, "pid")
        out[tid] = (plan.t, np.asarray(plan.pos), np.asarray(flown.pos))
    return out


def study(n: int) -> None:
    """Print the separation study over ``n`` randomised pairings."""
    start = time.perf_counter()
    sims = _simulated()
    sim_s = time.perf_counter() - start
    rng = random.Random(SEED)
    ids = sorted(sims)
    refused = {"reference": 0, "predicted": 0}
    least = np.inf
    start = time.perf_counter()
    for _ in range(n):
        a, b = rng.choice(ids), rng.choice(ids)
        dx, dy = rng.uniform(-0.6, 0.6), rng.uniform(0.0, 0.5)  # m: b from a, in x and lateral y
        shift = [np.array([s * dx / 2.0, s * dy / 2.0, 0.0]) for s in (1.0, -1.0)]
        (ta, ra, pa), (tb, rb, pb) = sims[a], sims[b]
        names = ["a", "b"]
        if first_breach(names, [(ta, ra + shift[0]), (tb, rb + shift[1])], MIN_M, "reference"):
            refused["reference"] += 1
            continue
        predicted = [(ta, pa + shift[0]), (tb, pb + shift[1])]
        if first_breach(names, predicted, MIN_M, "predicted"):
            refused["predicted"] += 1
            continue
        c = closest(names, predicted, "predicted")
        assert c is not None
        least = min(least, c.distance_m)
    check_s = time.perf_counter() - start
    admitted = n - sum(refused.values())
    print(f"\nseparation study: {n} pairings of the {len(ids)} bundled trials (seed {SEED}), min_m {MIN_M:g} m: "
          f"{refused['reference']} refused on the references, {refused['predicted']} more on the predicted "
          f"positions, {admitted} admitted; least predicted separation admitted {least:.3f} m "
          f"({sim_s:.1f} s simulating, {check_s * 1e3 / n:.2f} ms per pairing check)")
    target("separation study: least predicted separation among admitted pairings (m)", least, MIN_M,
           higher_is_better=True)


def four() -> None:
    """Print setpoint rate and send lateness per vehicle of four vehicles in one session, beside one alone."""
    alone = _fly([("alone", "S3-T3", 0.0)], 1.0)["vehicles"]["alone"]
    doc = _fly([(f"v{k}", "S3-T3", y) for k, y in enumerate((-0.45, -0.15, 0.15, 0.45))], 1.0)
    print(f"\nfour vehicles, S3-T3 at --speed 1 ({doc['wall_s']:.1f} s wall): rate Hz, send lateness p50 / p99 ms")
    print(f"  alone  {alone['setpoint_rate_hz']:.2f}  {alone['send_jitter_ms']['p50']:.3f} / "
          f"{alone['send_jitter_ms']['p99']:.3f}  (baseline)")
    rates, p99s = [], []
    for name, v in doc["vehicles"].items():
        j = v["send_jitter_ms"] or {}
        rates.append(v["setpoint_rate_hz"] or 0.0)
        p99s.append(j.get("p99") or float("inf"))
        print(f"  {name:<6} {rates[-1]:.2f}  {j.get('p50', float('nan')):.3f} / {p99s[-1]:.3f}  ({v['result']})")
    print(f"  replays started within {doc['start']['replay_start_spread_ms']} ms")
    target("four vehicles: slowest setpoint rate (Hz)", min(rates), 29.5, higher_is_better=True)
    target("four vehicles: worst send lateness p99 (ms)", max(p99s), 1.0, higher_is_better=False)


def main(argv: list[str]) -> None:
    """Run the pair flights, the study and the four-vehicle session (``--quick``: the study only, smaller)."""
    quick = "--quick" in argv
    if not quick:
        pair(5.0)
    study(200 if quick else PAIRINGS)
    if not quick:
        four()
    print(f"(load average {' '.join(f'{v:.1f}' for v in _load())})", file=sys.stdout)


def _load() -> tuple[float, ...]:
    import os

    return os.getloadavg()


