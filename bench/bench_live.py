"""Live sessions (issue 22): kick detection, mirror tracking with and without prediction, latency per stage.

1. Detection on the 13 annotated trials and on a 10-minute session (S8-T1 four
   times), each with drops, low-confidence frames and outliers injected, beside
   the baseline of counting every movement faster than the onset speed.
2. Prediction of the ankle alone (no vehicle), and mirror: the causal
   pipeline's setpoints (camera latency, prediction ahead by the source latency
   plus the vehicle's delay) flown in-process on the emulated flight stack, MSE
   and lag per axis against the ankle at the same instant, without prediction,
   predicted by the delay identified with feedforward (what `hil live` used)
   and by the delay of positions alone (what a live session sends), beside a
   perfect prediction (the ceiling) and the offline feedforward replay.
3. Marker tracker: a video rendered like the tests' (an ArUco marker moved
   along S7-T2, 640x480 MJPG), tracked error against the truth in mm and
   frames per second on one core (detection alone, and decoding included).
4. Latency (real processes, real zenoh on loopback, the emulated vehicle):
   pose received -> setpoint sent, beside the pipeline's own compute time;
   kick onset (truth) -> reward setpoint sent -> vehicle motion onset (telemetry).
   ``--quick`` skips the flights.

    python -m bench live [--quick | --mirror]
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import target
from hil.live.kicks import KickDetector, score_detection
from hil.live.pipeline import AnkleFilter, Placement
from hil.live.replay_source import FrameKind, ReplayOptions, plan_frames
from hil.scoring.metrics import mse
from safety.profile import DEFAULT_PROFILE
from trajectories import load_trajectory
from trajectories.dataset import bundled_ids, kick_annotations

FAULTS = ReplayOptions(drop=0.05, low_confidence=0.05, outliers=0.02, seed=1)
CONTROLLER = "mellinger"  # the paper's best
ROOT = Path(__file__).resolve().parents[1]


def _accepted(plan):
    """Yield (k, Estimate) of the accepted frames of a plan through the filter (no horizon)."""
    f = AnkleFilter()
    for k in range(plan.n):
        if plan.kind[k] is FrameKind.DROPPED:
            continue
        e = f.step(float(plan.t[k]), (float(plan.x[k]), float(plan.z[k])), float(plan.confidence[k]), (0.0, 0.0))
        if e.accepted:
            yield k, e


def _naive(plan) -> list[tuple[float, float]]:
    """The baseline: every crossing of the onset speed is a kick."""
    out, moving = [], False
    for k, e in _accepted(plan):
        fast = float(np.hypot(*e.velocity)) >= 0.04
        if fast and not moving:
            out.append((float(plan.t[k]), float(plan.t[k])))
        moving = fast
    return out


def _truth(tid: str, repeat: int) -> list[tuple[float, float]]:
    tr = load_trajectory(tid)
    period = float(tr.t[-1] - tr.t[0]) + 1.0 / tr.fps
    return [(m.onset_s + i * period, m.peak_s + i * period) for i in range(repeat) for m in kick_annotations(tid)]


def _score(tids, repeat: int):
    det, naive = [], []
    for tid in tids:
        plan = plan_frames(load_trajectory(tid), ReplayOptions(**{**FAULTS.__dict__, "repeat": repeat}))
        d = KickDetector()
        for k, e in _accepted(plan):
            d.step(float(plan.t[k]), e.filtered, e.velocity)
        truth = _truth(tid, repeat)
        det.append(score_detection([(k.onset_s, k.detected_s) for k in d.kicks], truth))
        naive.append(score_detection(_naive(plan), truth))
    return det, naive


def _pooled(scores) -> tuple[float, float, float]:
    found = sum(s.detected for s in scores)
    true = sum(s.true_kicks for s in scores)
    matched = sum(s.matched for s in scores)
    errs = [e for s in scores for e in s.onset_error_s]
    return matched / max(found, 1), matched / max(true, 1), float(np.percentile(errs, 90)) if errs else float("nan")


def detection() -> None:
    """Print and record the detection scores."""
    print("kick detection (drops 5 %, low confidence 5 %, outliers 2 %; seed 1)")
    print(f"{'session':<28} {'kicks':>6} {'precision':>10} {'recall':>7} {'onset p90 [ms]':>15}   baseline P / R")
    for name, tids, repeat in (("13 trials", bundled_ids(), 1), ("10-min session (S8-T1 x4)", ("S8-T1",), 4)):
        det, naive = _score(tids, repeat)
        p, r, on = _pooled(det)
        bp, br, _ = _pooled(naive)
        print(f"{name:<28} {sum(s.true_kicks for s in det):>6} {p:>10.3f} {r:>7.3f} {on * 1000:>15.0f}   "
              f"{bp:.3f} / {br:.3f}")
        target(f"live detection precision, {name}", p, 0.9, higher_is_better=True)
        target(f"live detection recall, {name}", r, 0.9, higher_is_better=True)
        target(f"live detection onset error p90 [s], {name}", on, 0.1, higher_is_better=False)


def _live_setpoints(tid: str, profile, delay: tuple[float, float], predict: bool, oracle: bool = False,
                    ff: tuple[bool, bool] = (False, False), accel_limit: float = 0.0):
    """Return (arrival s, setpoints (N, 3), velocities and accelerations ((N, 3), (N, 3)) or None, ankle truth placed
    (N, 3)) of the causal pipeline on a replayed camera.

    ``ff`` (x, z): the axes whose setpoints carry feedforward, as `hil.live.rules.Mirror` sends it (it builds
    them, its acceleration bounded by ``accel_limit`` m/s^2). ``oracle``: the setpoint is the true ankle ``delay``
    after arrival (a perfect prediction: the ceiling), its velocity and acceleration the truth's there (bounded
    alike).
    """
    from hil.live.rules import Mirror

    plan = plan_frames(load_trajectory(tid), ReplayOptions(latency_s=0.03, jitter_s=0.003, seed=2))
    f = AnkleFilter()
    s = profile.placement.scale
    rule = Mirror((s if ff[0] else 0.0, s if ff[1] else 0.0), accel_limit)
    arrive, sp, vel, acc, ref = [], [], [], [], []
    placement = None
    last = -1.0
    for k in range(plan.n):
        lat = float(plan.publish[k] - plan.t[k])
        h = (lat + delay[0], lat + delay[1]) if predict else (0.0, 0.0)
        e = f.step(float(plan.t[k]), (float(plan.x[k]), float(plan.z[k])), float(plan.confidence[k]), h)
        if placement is None:
            placement = Placement(tuple(profile.placement.origin), profile.placement.scale, e.measured)
        ta = max(float(plan.publish[k]), last + 1e-4)
        last = ta
        arrive.append(ta)
        sp.append(rule.target(ta, placement.lab(e.predicted), placement.lab(e.filtered), e))
        v, a = rule.feedforward(ta) or ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        if oracle:
            d, at = 1.0 / 30.0, (ta + delay[0], ta + delay[1])
            y = [[float(np.interp(at[i] + o, plan.t, tr)) for o in (-d, 0.0, d)]
                 for i, tr in enumerate((plan.true_x, plan.true_z))]
            sp[-1] = placement.lab((y[0][1], y[1][1]))
            dv = [(b[2] - b[0]) / (2 * d) for b in y]
            da = [min(max(s * (b[2] - 2 * b[1] + b[0]) / (d * d), -accel_limit), accel_limit) for b in y]
            v = (s * dv[0] if ff[0] else 0.0, 0.0, s * dv[1] if ff[1] else 0.0)
            a = (da[0] if ff[0] else 0.0, 0.0, da[1] if ff[1] else 0.0)
        vel.append(v)
        acc.append(a)
        tx, tz = np.interp(ta, plan.t, plan.true_x), np.interp(ta, plan.t, plan.true_z)
        ref.append(placement.lab((float(tx), float(tz))))
    sent = (np.asarray(vel), np.asarray(acc)) if any(ff) else None
    return np.asarray(arrive), np.asarray(sp), sent, np.asarray(ref)


def _axis_scores(t, ref, flown) -> tuple[float, float, float, float]:
    """Return (MSE x, MSE z, lag x, lag z) of a flight against the ankle (m^2, s)."""
    from hil.scoring.metrics import lag

    return (mse(ref[:, 0], flown[:, 0]), mse(ref[:, 2], flown[:, 2]), lag(t, ref[:, 0], flown[:, 0]),
            lag(t, ref[:, 2], flown[:, 2]))


def prediction() -> None:
    """Print how well the pipeline predicts the ankle ahead, without a vehicle, beside the damped velocity."""
    print("\nankle prediction (13 trials, camera 30 ms): error of no prediction / error of the prediction, x+z")
    print(f"{'horizon [s]':>12} {'damped velocity':>16} {'pipeline predictor':>19}")
    for h in (0.16, 0.3, 0.45):
        hold = vel = pred = 0.0
        for tid in bundled_ids():
            plan = plan_frames(load_trajectory(tid), ReplayOptions(latency_s=0.03, jitter_s=0.003, seed=2))
            f = AnkleFilter()
            for k in range(plan.n):
                t = float(plan.t[k])
                e = f.step(t, (float(plan.x[k]), float(plan.z[k])), float(plan.confidence[k]), (h, h))
                if t + h > plan.t[-1]:
                    break
                tx, tz = np.interp(t + h, plan.t, plan.true_x), np.interp(t + h, plan.t, plan.true_z)
                g = f.gain(h)
                fx, fz = e.filtered
                vx, vz = e.velocity
                hold += (fx - tx) ** 2 + (fz - tz) ** 2
                vel += (fx + g * vx - tx) ** 2 + (fz + g * vz - tz) ** 2
                pred += (e.predicted[0] - tx) ** 2 + (e.predicted[1] - tz) ** 2
        print(f"{h:>12.2f} {hold / vel:>16.2f} {hold / pred:>19.2f}")


# the trials the mirror's choices were tuned on (every other one of the 13); the rest are held out
MIRROR_TUNE = bundled_ids()[0::2]


def _mirror_variants(controller: str, profile):
    """Return (name, delay, predict, oracle, ff) of the mirror rows of ``controller``, and its delays' legend."""
    from hil.live.pipeline import mirror_delay, position_only_delay
    from hil.replay.tracking import emulator_model

    model = emulator_model(profile, controller, 29.97)
    with_ff = (max(float(model.delay_s["x"]), 0.0), max(float(model.delay_s["z"]), 0.0))
    alone = position_only_delay(profile, controller, 29.97)
    now, ff = mirror_delay(profile, controller, 29.97)
    legend = (f"identified delay with feedforward x {with_ff[0]:.3f} z {with_ff[1]:.3f} s, of positions alone "
              f"x {alone[0]:.3f} z {alone[1]:.3f} s; hil live: x {now[0]:.3f} z {now[1]:.3f} s, velocity and "
              f"acceleration in {''.join(a for a, on in zip('xz', ff, strict=True) if on) or 'none'}")
    none = (False, False)
    return (("live, no prediction", (0.0, 0.0), False, False, none),
            ("live, no prediction, filtered velocity in z", (0.0, 0.0), False, False, (False, True)),
            ("live, predicted by the delay identified with ff", with_ff, True, False, none),
            ("live, predicted by the position-only delay", alone, True, False, none),
            ("hil live: x position-only, z with vel., acc.", now, True, False, ff),
            ("perfect prediction by the position-only delay", alone, True, True, none),
            ("perfect prediction as hil live (its ceiling)", now, True, True, ff)), legend


def _gm(base: dict, total: dict, tids) -> float:
    return float(np.exp(np.mean([np.log(base[t] / total[t]) for t in tids])))


def mirror(controllers: tuple[str, ...] = (CONTROLLER, "pid", "lee")) -> None:
    """Print and record live mirror MSE/lag per axis with and without prediction, beside offline feedforward."""
    from hil.batch.simulate import simulate_plan
    from hil.live.rules import MIRROR_ACCEL_MPS2
    from hil.replay.plan import Plan, build_plan

    profile = DEFAULT_PROFILE
    held_out = [t for t in bundled_ids() if t not in MIRROR_TUNE]
    for controller in controllers:
        variants, legend = _mirror_variants(controller, profile)
        print(f"\nmirror on the in-process {controller}, 13 trials, camera 30 ms; {legend}")
        print(f"{'setpoints':<48} {'MSE x':>7} {'MSE z':>7} {'lag x':>6} {'lag z':>6} {'clamped':>8} {'ratio':>6} "
              f"{'tune':>5} {'held':>5}   (MSE: mean of the trials, 1e-3 m^2; lag: median, s; ratio: geometric "
              "mean of no prediction / this, over the 13, the tuning half and the held-out half)")
        base = None
        for name, delay, predict, oracle, ff in variants:
            rows, clamped, n, total = [], 0, 0, {}
            for tid in bundled_ids():
                t, sp, sent, ref = _live_setpoints(tid, profile, delay, predict, oracle, ff,
                                                   MIRROR_ACCEL_MPS2.get(controller, 0.0))
                vel, acc = sent if sent is not None else (None, None)
                flown = simulate_plan(Plan(t=t - t[0], pos=sp, vel=vel, acc=acc, ref=ref, fps=29.97), profile,
                                      controller)
                rows.append(_axis_scores(t, ref, flown.pos))
                total[tid] = rows[-1][0] + rows[-1][1]
                clamped, n = clamped + flown.guarded.stats.clamped, n + t.size
            a = np.asarray(rows)
            base = total if base is None else base
            gm = _gm(base, total, bundled_ids())
            print(f"{name:<48} {a[:, 0].mean() * 1e3:>7.3f} {a[:, 1].mean() * 1e3:>7.3f} {np.median(a[:, 2]):>6.3f} "
                  f"{np.median(a[:, 3]):>6.3f} {clamped / n:>7.0%} {gm:>6.2f} {_gm(base, total, MIRROR_TUNE):>5.2f} "
                  f"{_gm(base, total, held_out):>5.2f}")
            if controller == CONTROLLER and name.startswith("hil live"):
                target("live mirror MSE ratio without/with prediction (geometric mean, 13 trials)", gm, 2.0,
                       higher_is_better=True)
        rows = []
        for tid in bundled_ids():
            ff_plan = build_plan(load_trajectory(tid), profile, True, controller)
            rows.append(_axis_scores(ff_plan.t, ff_plan.ref, simulate_plan(ff_plan, profile, controller).pos))
        a = np.asarray(rows)
        print(f"{'offline feedforward (the whole future known)':<48} {a[:, 0].mean() * 1e3:>7.3f} "
              f"{a[:, 1].mean() * 1e3:>7.3f} {np.median(a[:, 2]):>6.3f} {np.median(a[:, 3]):>6.3f}")


def _pipeline_compute_us() -> float:
    """Return the p99 (us) of the pipeline alone per sample: filter, placement, guard (no zenoh, no threads)."""
    from safety.guard import Guard

    tr = load_trajectory("S6-T1")
    f, g = AnkleFilter(), Guard(DEFAULT_PROFILE)
    p = Placement((0.0, 0.0, 1.0), 1.0, (float(tr.x[0]), float(tr.z[0])))
    us = []
    for k in range(tr.n):
        t0 = time.perf_counter()
        e = f.step(float(tr.t[k]), (float(tr.x[k]), float(tr.z[k])), 1.0, (0.16, 0.16))
        g.apply(float(tr.t[k]), p.lab(e.predicted))
        us.append((time.perf_counter() - t0) * 1e6)
    return float(np.percentile(us, 99))


def _session(out: Path, trial: str, instance: int, extra: list[str], source_extra: list[str]) -> None:
    hil = [sys.executable, "-m", "hil"]
    key = "pose/bench/ankle"
    src = subprocess.Popen(hil + ["pose", "replay", trial, "--key", key, "--instance", str(instance),
                                  "--wait-subscriber", "180", "--truth", str(out) + ".truth.csv", *source_extra],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        subprocess.run(hil + ["live", "--vehicle", "emulated", "--pose", key, "--instance", str(instance),
                              "--controller", CONTROLLER, "--out", str(out), *extra],
                       cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=600, check=True)
    finally:
        src.wait(timeout=60)


def _column(path: Path, name: str, keep=lambda row: True) -> np.ndarray:
    with open(path) as fh:
        return np.asarray([float(r[name]) for r in csv.DictReader(fh) if keep(r)])


def _motion_onsets(run: Path) -> dict[float, float]:
    """Return, per flown bob (keyed by its send instant), s from its setpoint to the vehicle 5 mm higher."""
    with open(run / "telemetry.csv") as fh:
        tel = [(float(r["vehicle_t"]), float(r["z"])) for r in csv.DictReader(fh) if r["source"] == "vehicle"]
    vt = np.asarray([t for t, _ in tel])
    z = np.asarray([v for _, v in tel])
    out = {}
    with open(run / "rewards.csv") as fh:
        for r in csv.DictReader(fh):
            if r["outcome"] not in ("flown", "lowered"):
                continue
            t0 = float(r["t_start"])
            k = int(np.searchsorted(vt, t0))
            if k >= vt.size:
                continue
            up = np.flatnonzero(z[k:] > z[k] + 0.005)
            if up.size and vt[k + up[0]] - t0 < 1.0:
                out[float(r["sent_monotonic_s"])] = float(vt[k + up[0]] - t0)
    return out


def latency(instance: int = 39) -> None:
    """Fly a mirror session and a reward session; print and record the latencies per stage."""
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        mirror_dir, reward_dir = Path(tmp) / "mirror", Path(tmp) / "reward"
        _session(mirror_dir, "S6-T1", instance, ["--vehicle-delay", "0.13"], [])
        total = _column(mirror_dir / "latency.csv", "total_us", lambda r: r["accepted"] == "1")
        compute = _pipeline_compute_us()
        p99 = float(np.percentile(total, 99)) / 1000.0
        print("\nlatency on loopback (mirror, S6-T1, emulated vehicle; ms)")
        print(f"pose received -> setpoint sent: p50 {np.percentile(total, 50) / 1000:.3f}, p99 {p99:.3f}, "
              f"max {total.max() / 1000:.3f} over {total.size} samples; baseline (pipeline compute alone, "
              f"no zenoh, no threads) p99 {compute / 1000:.3f}")
        runq = _column(mirror_dir / "latency.csv", "runq_us", lambda r: r["accepted"] == "1")
        cpu = total - runq
        print(f"  of which waiting for a CPU (the session thread's run queue): "
              f"p50 {np.percentile(runq, 50) / 1000:.3f}, "
              f"p99 {np.percentile(runq, 99) / 1000:.3f}; the rest, on a CPU: p50 {np.percentile(cpu, 50) / 1000:.3f}, "
              f"p99 {np.percentile(cpu, 99) / 1000:.3f} (load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
        target("live pose received -> setpoint sent p99 [ms]", p99, 2.0, higher_is_better=False)
        _session(reward_dir, "S6-T1", instance, ["--rule", "reward", "--vehicle-delay", "0.13"], [])
        t0 = _column(Path(str(reward_dir) + ".truth.csv"), "t")[0]
        sent = _column(reward_dir / "rewards.csv", "sent_monotonic_s", lambda r: r["outcome"] != "during reward")
        det = _column(reward_dir / "rewards.csv", "kick_detected_s", lambda r: r["outcome"] != "during reward")
        truth = [(t0 + a, t0 + b) for a, b in _truth("S6-T1", 1)]
        lags = []
        for d, s in zip(det, sent, strict=True):
            hit = [a for a, b in truth if a - 0.15 <= d <= b + 0.15]
            if hit:
                lags.append(s - hit[0])
        motion = _motion_onsets(reward_dir)
        to_motion = []
        for d, s in zip(det, sent, strict=True):
            hit = [a for a, b in truth if a - 0.15 <= d <= b + 0.15]
            if hit and s in motion:
                to_motion.append(s - hit[0] + motion[s])
        src_ms = _column(reward_dir / "latency.csv", "source_ms", lambda r: r["accepted"] == "1")
        lp99 = float(np.percentile(lags, 99)) * 1000.0
        print(f"kick onset (truth) -> reward setpoint sent: p50 {np.percentile(lags, 50) * 1000:.0f}, p99 {lp99:.0f} "
              f"over {len(lags)} rewarded kicks; the source's own latency p50 {np.percentile(src_ms, 50):.1f}")
        target("live kick onset -> reward setpoint p99 minus source latency [ms]",
               lp99 - float(np.percentile(src_ms, 50)), 150.0, higher_is_better=False)
        mp99 = float(np.percentile(to_motion, 99)) * 1000.0
        print(f"kick onset (truth) -> vehicle motion onset (telemetry, 5 mm up): p50 "
              f"{np.percentile(to_motion, 50) * 1000:.0f}, p99 {mp99:.0f} over {len(to_motion)} bobs")
        target("live kick onset -> vehicle motion onset p99 minus source latency [ms]",
               mp99 - float(np.percentile(src_ms, 50)), 300.0, higher_is_better=False)


def tracker() -> None:
    """Print and record the marker tracker's error and rate on a rendered video."""
    sys.path.insert(0, str(ROOT / "tests"))
    from video_support import MARKER_ID, MARKER_SIZE_M, render

    from hil.live.video_source import MarkerSpec, track

    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        video = Path(tmp) / "marker.avi"
        truth = render(video)
        start = time.perf_counter()
        frames = list(track(str(video), MarkerSpec(MARKER_ID, MARKER_SIZE_M), pace=False))
        wall = time.perf_counter() - start
    seen = [f for f in frames if not isinstance(f, int)]
    err = np.array([np.hypot(f.x - truth[f.frame, 0], f.y - truth[f.frame, 1]) for f in seen]) * 1000.0
    detect_fps = 1.0 / float(np.median([f.detect_s for f in seen]))
    print(f"\nmarker tracker, 640x480, {len(frames)} frames, marker in {len(seen)}: "
          f"error p50 {np.percentile(err, 50):.2f} mm, p95 {np.percentile(err, 95):.2f} mm; "
          f"{detect_fps:.0f} fps detection alone, {len(frames) / wall:.0f} fps with decoding (one core)")
    target("live marker tracker error p95 [mm]", float(np.percentile(err, 95)), 2.0, higher_is_better=False)
    target("live marker tracker rate with decoding [fps]", len(frames) / wall, 60.0, higher_is_better=True)


def main(argv: list[str]) -> None:
    """Run the live benchmarks (``--quick``: without the flights; ``--mirror``: the mirror alone)."""
    if "--mirror" in argv:
        mirror()
        return
    detection()
    tracker()
    prediction()
    mirror()
    if "--quick" not in argv:
        latency()
