"""The mocap bridge's in-process figures for bench/bench_bridge.py: the cost of each stage of the sample path
(wall and thread CPU, hot and at the stream's spacing) and the filter's accuracy against the raw samples."""

from __future__ import annotations

import math
import random
import socket
import time

import numpy as np


def bench_stages(n: int = 5000, spaced: int = 400) -> list[list[str]]:
    """Mean wall and CPU (thread_time) µs per sample of each stage of the sample path, in order.

    Twice: ``n`` samples back to back (hot caches), then ``spaced`` samples 1/360 s apart, as a 360 Hz
    stream arrives (other processes run in between and the caches go cold: what the bridge really pays).
    """
    from firmware_model.wire.pose import encode_pose, parse_pose
    from mocap_bridge.bridge import Route, _Body, _fast_state_doc
    from mocap_bridge.track import Track
    from mocap_bridge.vehicle_link import VehicleLink

    rng = random.Random(1)
    payloads = [encode_pose(1.0 + k / 360.0, (rng.gauss(0, 5e-4), 0.0, 1.0), (1.0, 0.0, 0.0, 0.0))
                for k in range(n + spaced)]
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))  # the datagrams go somewhere real, and are dropped unread
    link = VehicleLink(f"udpout:127.0.0.1:{sink.getsockname()[1]}", sysid=1)
    track = Track()
    body = _Body(Route("b0", link.url), track, link, state_pub=None)
    names = ["parse_pose (JSON)", "Track.update (closed-form step + gate)", "VehicleLink.send (ODOMETRY + sendto)",
             "state payload"]
    acc = [[0.0, 0.0, 0.0] for _ in names]  # hot wall, hot cpu, spaced cpu
    steps = (parse_pose, track.update, lambda e: link.send(e) or e, lambda e: _fast_state_doc(body, e, time.time()))
    try:
        for k, p in enumerate(payloads):
            phase = 0 if k < n else 1
            if phase:
                time.sleep(1.0 / 360.0)
            stamps = [(time.perf_counter(), time.thread_time())]
            for step in steps:
                p = step(p)  # each stage's output is the next one's input
                stamps.append((time.perf_counter(), time.thread_time()))
            for i in range(len(names)):
                if phase:
                    acc[i][2] += stamps[i + 1][1] - stamps[i][1]
                else:
                    acc[i][0] += stamps[i + 1][0] - stamps[i][0]
                    acc[i][1] += stamps[i + 1][1] - stamps[i][1]
    finally:
        link.close()
        sink.close()
    rows = [[name, f"{w / n * 1e6:.1f}", f"{c / n * 1e6:.1f}", f"{cs / spaced * 1e6:.1f}"]
            for name, (w, c, cs) in zip(names, acc)]
    rows.append(["total", f"{sum(a[0] for a in acc) / n * 1e6:.1f}", f"{sum(a[1] for a in acc) / n * 1e6:.1f}",
                 f"{sum(a[2] for a in acc) / spaced * 1e6:.1f}"])
    return rows


def bench_alternatives(n: int = 5000, spaced: int = 400) -> list[list[str]]:
    """Mean wall and CPU µs per sample of each lever's two sides, on the same samples (hot, then spaced 1/360 s)."""
    from firmware_model.wire.pose import encode_pose, encode_pose_binary, parse_pose, parse_pose_binary
    from mocap_bridge.track import FilterConfig, KalmanStep, Track

    rng = random.Random(1)
    samples = [(1.0 + k / 360.0, (rng.gauss(0, 5e-4), 0.0, 1.0), (1.0, 0.0, 0.0, 0.0)) for k in range(n + spaced)]
    poses = [parse_pose(encode_pose(*s)) for s in samples]
    cases = [("parse_pose (JSON)", parse_pose, [encode_pose(*s) for s in samples]),
             ("parse_pose_binary", parse_pose_binary, [encode_pose_binary(*s) for s in samples]),
             ("Track.update, filterpy step", Track(FilterConfig(step=KalmanStep.FILTERPY)).update, poses),
             ("Track.update, closed-form step", Track().update, poses)]
    rows = []
    for name, fn, inputs in cases:
        w0, c0 = time.perf_counter(), time.thread_time()
        for x in inputs[:n]:
            fn(x)
        w1, c1 = time.perf_counter(), time.thread_time()
        cs = 0.0
        for x in inputs[n:]:
            time.sleep(1.0 / 360.0)
            c2 = time.thread_time()
            fn(x)
            cs += time.thread_time() - c2
        rows.append([name, f"{(w1 - w0) / n * 1e6:.1f}", f"{(c1 - c0) / n * 1e6:.1f}", f"{cs / spaced * 1e6:.1f}"])
    return rows


def closed_form_update_many(x: np.ndarray, P: np.ndarray, y: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    """Return the posterior (x, P) of N bodies at once: ``mocap_bridge.track._closed_form_update`` in numpy.

    x : (N, 2, 3) position and velocity rows (m, m/s); P : (N, 2, 2) per-axis covariance; y : (N, 3)
    innovations (m); r : R per axis (m^2). The vectorised lever of issue 25, measured against N scalar
    updates by ``bench_vectorised`` (tests/test_mocap_track.py holds it to filterpy's step).
    """
    a, b, c, d = P[:, 0, 0], P[:, 0, 1], P[:, 1, 0], P[:, 1, 1]
    k0, k1 = a / (a + r), c / (a + r)
    x_post = x.copy()
    x_post[:, 0, :] += k0[:, None] * y
    x_post[:, 1, :] += k1[:, None] * y
    g = 1.0 - k0
    a0, a1, c0, c1 = g * a, g * b, c - k1 * a, d - k1 * b
    P_post = np.empty_like(P)
    P_post[:, 0, 0] = a0 * g + r * k0 * k0
    P_post[:, 0, 1] = a1 - a0 * k1 + r * k0 * k1
    P_post[:, 1, 0] = c0 * g + r * k1 * k0
    P_post[:, 1, 1] = c1 - c0 * k1 + r * k1 * k1
    return x_post, P_post


def bench_vectorised(bodies: int = 10, frames: int = 2000) -> list[list[str]]:
    """CPU µs per body of one frame's measurement updates: N scalar closed-form calls vs numpy over the N bodies.

    Both start from and end in the tracks' representation (Python lists), so numpy pays its gather and scatter.
    """
    from mocap_bridge.track import _closed_form_update

    rng = random.Random(4)
    xs = [[[rng.gauss(0, 1) for _ in range(3)], [rng.gauss(0, 1) for _ in range(3)]] for _ in range(bodies)]
    ps = [[[1e-6, 1e-5], [1e-5, 1e-3]] for _ in range(bodies)]
    ys = [tuple(rng.gauss(0, 1e-3) for _ in range(3)) for _ in range(bodies)]
    r = 2.5e-7

    def scalar() -> None:
        for x, p, y in zip(xs, ps, ys, strict=True):
            _closed_form_update(x, p, y, r)

    def vectorised() -> None:
        x_post, p_post = closed_form_update_many(np.array(xs), np.array(ps), np.array(ys), r)
        x_post.tolist(), p_post.tolist()

    rows = []
    for name, fn in ((f"{bodies} scalar closed-form updates", scalar), (f"numpy over {bodies} bodies", vectorised)):
        c0 = time.thread_time()
        for _ in range(frames):
            fn()
        rows.append([name, f"{(time.thread_time() - c0) / frames / bodies * 1e6:.2f}"])
    return rows


def bench_accuracy() -> list[list[str]]:
    """3-D RMS error of the filter against the raw samples on a known noisy path (as tests/test_mocap_track.py)."""

    from firmware_model.wire.pose import PoseSample
    from mocap_bridge.track import FilterConfig, Track

    rows = []
    for noise in (0.0005, 0.002):
        rng = random.Random(3)
        track = Track(FilterConfig(noise_m=noise))
        w = 2 * math.pi * 0.5
        sums = [0.0, 0.0, 0.0, 0.0]
        prev = None
        n = 0
        for k in range(1200):
            t = k / 120.0 + rng.uniform(-0.0005, 0.0005)
            p = (0.2 * math.sin(w * t), 0.1 * math.cos(w * t), 1.0 + 0.06 * math.sin(2 * w * t))
            v = (0.2 * w * math.cos(w * t), -0.1 * w * math.sin(w * t), 0.12 * w * math.cos(2 * w * t))
            m = tuple(a + rng.gauss(0.0, noise) for a in p)
            est = track.update(PoseSample(t, m, (1.0, 0.0, 0.0, 0.0)))
            if k > 120:
                d = [(m[i] - prev[1][i]) / (t - prev[0]) for i in range(3)]
                sums[0] += sum((est.pos[i] - p[i]) ** 2 for i in range(3))
                sums[1] += sum((m[i] - p[i]) ** 2 for i in range(3))
                sums[2] += sum((est.vel[i] - v[i]) ** 2 for i in range(3))
                sums[3] += sum((d[i] - v[i]) ** 2 for i in range(3))
                n += 1
            prev = (t, m)
        r = [math.sqrt(x / n) for x in sums]
        rows.append([f"{noise * 1e3:.1f} mm noise, 120 Hz", f"{r[0] * 1e3:.2f}", f"{r[1] * 1e3:.2f}",
                     f"{r[2]:.3f}", f"{r[3]:.3f}", f"{r[2] / r[3]:.2f}"])
    return rows
