"""The setpoint guard: never outside the fence minus the margin, never faster than max_speed, NaN refused.

Property tests run random paths (inside and far outside the fence, random
time steps) through random valid profiles.
"""

import dataclasses
import math
import pickle

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safety.guard import Guard, GuardedPath, GuardedSetpoint, GuardStats
from safety.profile import DEFAULT_PROFILE, profile_from_mapping
from trajectories.errors import SafetyRefusal

TOL = 1e-9  # relative: floating-point rounding of step / dt


@st.composite
def profiles(draw):
    lo = [draw(st.floats(-3.0, 0.0)) for _ in range(3)]
    size = [draw(st.floats(0.5, 4.0)) for _ in range(3)]
    margin = draw(st.floats(0.0, 0.2))
    hi = [a + s for a, s in zip(lo, size)]
    origin = [draw(st.floats(a + margin, b - margin)) for a, b in zip(lo, hi)]
    return profile_from_mapping({
        "placement": {"origin": origin},
        "fence": {"min": lo, "max": hi, "margin": margin},
        "limits": {"max_speed": draw(st.floats(0.05, 5.0)), "max_accel": draw(st.floats(0.5, 40.0))},
    }, source="hypothesis")


@st.composite
def paths(draw):
    n = draw(st.integers(2, 60))
    dt = draw(st.lists(st.floats(0.002, 0.2), min_size=n, max_size=n))
    t = np.cumsum(dt)
    coord = st.floats(-5.0, 5.0)
    pos = np.array(draw(st.lists(st.tuples(coord, coord, coord), min_size=n, max_size=n)))
    if draw(st.booleans()):  # a smooth-ish walk instead of independent jumps
        pos = pos[0] + np.cumsum(0.02 * pos, axis=0)
    return t, pos


def inner(profile):
    return np.array(profile.fence.inner_min), np.array(profile.fence.inner_max)


FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.sim
@FAST
@given(profiles(), paths())
def test_no_guarded_setpoint_leaves_the_fence_minus_margin(profile, path):
    t, pos = path
    out = Guard(profile).apply_path(t, pos)
    lo, hi = inner(profile)
    assert np.all(out.pos >= lo) and np.all(out.pos <= hi)


@pytest.mark.sim
@FAST
@given(profiles(), paths())
def test_no_guarded_step_is_faster_than_max_speed(profile, path):
    t, pos = path
    out = Guard(profile).apply_path(t, pos)
    speed = np.linalg.norm(np.diff(out.pos, axis=0), axis=1) / np.diff(t)
    assert np.all(speed <= profile.limits.max_speed * (1 + TOL) + 1e-12)


@pytest.mark.sim
@FAST
@given(profiles(), paths())
def test_acceleration_limit_holds_except_for_counted_fence_stops(profile, path):
    t, pos = path
    out = Guard(profile).apply_path(t, pos)
    v = np.diff(out.pos, axis=0) / np.diff(t)[:, None]
    v = np.vstack([np.zeros(3), v])  # the guard starts at rest on the first setpoint
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    over = dv > profile.limits.max_accel * np.diff(t) * (1 + 1e-6) + 1e-12
    assert int(over.sum()) <= out.stats.accel_exceeded


@pytest.mark.sim
@settings(max_examples=60, deadline=None)
@given(profiles(), paths(), st.booleans())
def test_apply_path_is_identical_to_apply_per_row(profile, path, feedforward):
    t, pos = path
    vel = np.sin(pos) * 3.0 if feedforward else None
    acc = np.cos(pos) * 30.0 if feedforward else None
    whole = Guard(profile).apply_path(t, pos, vel, acc)
    g = Guard(profile)
    rows = [g.apply(t[k], pos[k], None if vel is None else vel[k], None if acc is None else acc[k]) for k in range(len(t))]
    assert np.array_equal(whole.pos, np.array([r.pos for r in rows]))
    assert np.array_equal(whole.clamped, np.array([r.clamped for r in rows]))
    if feedforward:
        assert np.array_equal(whole.vel, np.array([r.vel for r in rows]))
        assert np.array_equal(whole.acc, np.array([r.acc for r in rows]))
    else:
        assert whole.vel is None and all(r.vel is None and r.acc is None for r in rows)
    assert whole.stats == g.stats
    assert whole.setpoint(len(t) - 1) == rows[-1]


@pytest.mark.sim
@settings(max_examples=60, deadline=None)
@given(paths(), st.integers(0, 59), st.sampled_from(["t", "pos", "vel", "acc"]), st.integers(0, 2),
       st.sampled_from([math.nan, math.inf, -math.inf]))
def test_non_finite_value_is_refused_naming_index_and_field(path, k, field, axis, bad):
    t, pos = path
    k = k % len(t)
    t, pos = t.copy(), pos.copy()
    vel, acc = np.zeros_like(pos), np.zeros_like(pos)
    arr = {"t": t, "pos": pos, "vel": vel, "acc": acc}[field]
    if field == "t":
        arr[k] = bad
    else:
        arr[k, axis] = bad
    label = "t" if field == "t" else f"{field}.{'xyz'[axis]}"
    g = Guard(DEFAULT_PROFILE)
    with pytest.raises(SafetyRefusal, match=rf"setpoint {k}\b.*{label} is"):
        g.apply_path(t, pos, vel, acc)
    assert g.stats.clamped == 0 and g.stats.breaches == 0  # nothing was shaped before the refusal
    g = Guard(DEFAULT_PROFILE)
    with pytest.raises(SafetyRefusal, match=rf"setpoint {k}\b.*{label} is"):
        for j in range(len(t)):
            g.apply(t[j], pos[j], vel[j], acc[j])


@pytest.mark.unit
def test_non_finite_yaw_is_refused():
    with pytest.raises(SafetyRefusal, match=r"setpoint 0 .*yaw is nan"):
        Guard(DEFAULT_PROFILE).apply(0.0, (0.0, 0.0, 1.0), yaw=math.nan)


@pytest.mark.unit
def test_time_going_backwards_is_refused():
    g = Guard(DEFAULT_PROFILE)
    g.apply(1.0, (0, 0, 1))
    with pytest.raises(SafetyRefusal, match=r"setpoint 1 .*t: must increase"):
        g.apply(1.0, (0, 0, 1))
    with pytest.raises(SafetyRefusal, match=r"setpoint 2 .*t: must increase"):
        Guard(DEFAULT_PROFILE).apply_path([0.0, 0.1, 0.1], np.zeros((3, 3)) + [0, 0, 1])


@pytest.mark.unit
def test_feasible_trajectory_passes_bit_for_bit():
    t = np.arange(300) / 30.0
    # 4 cm at 1 Hz: 0.25 m/s, 1.6 m/s^2, well within the default limits, starting at rest
    pos = np.c_[0.04 * (1 - np.cos(2 * np.pi * t)), np.zeros_like(t), 1.0 + 0.02 * (1 - np.cos(2 * np.pi * t))]
    out = Guard(DEFAULT_PROFILE).apply_path(t, pos, np.zeros_like(pos), np.zeros_like(pos))
    assert np.array_equal(out.pos, pos)
    assert out.stats.clamped == 0 and out.stats.breaches == 0 and not out.clamped.any()


@pytest.mark.unit
def test_step_is_approached_within_the_limits_without_overshoot_and_then_tracked_exactly():
    t = np.arange(120) / 30.0
    pos = np.c_[np.zeros_like(t), np.zeros_like(t), 1.0 + 0.3 * (t >= 1.0)]
    out = Guard(DEFAULT_PROFILE).apply_path(t, pos)
    z = out.pos[:, 2]
    v = np.diff(z) * 30.0
    assert np.all(np.diff(z) >= 0.0) and z.max() == 1.3  # monotonic: no overshoot at all
    assert np.abs(v).max() <= 1.0 + 1e-9 and np.abs(v).max() > 0.5  # fast, within max_speed
    assert np.all(np.abs(np.diff(v)) <= 8.0 / 30.0 * (1 + 1e-9))  # and never more than max_accel
    settled = np.flatnonzero(z == 1.3)
    assert settled.size and t[settled[0]] < 3.0  # on the step again within 2 s
    assert np.array_equal(z[settled[0]:], pos[settled[0]:, 2])  # then exactly on the target


@pytest.mark.unit
def test_setpoints_outside_the_fence_are_clamped_and_counted_as_breaches():
    g = Guard(DEFAULT_PROFILE)
    a = g.apply(0.0, (0.0, 0.0, 1.0), vel=(0.1, 0.0, 0.1), acc=(0.0, 0.0, 0.0))
    assert a.pos == (0.0, 0.0, 1.0) and not a.clamped
    # z far above the fence: clamped to 1.9 (2.0 - margin) in time, feedforward on z zeroed
    outs = [g.apply(k / 30.0, (0.0, 0.0, 5.0), vel=(0.2, 0.0, 3.0), acc=(0.0, 0.0, 20.0)) for k in range(1, 120)]
    assert max(o.pos[2] for o in outs) == pytest.approx(1.9) and all(o.pos[2] <= 1.9 for o in outs)
    assert all(o.vel[2] == 0.0 and o.acc[2] == 0.0 for o in outs)
    assert all(o.vel[0] == 0.2 for o in outs)  # an unclamped axis keeps its (within-limit) feedforward
    assert g.stats.breaches == 119 and g.stats.clamped == 119


@pytest.mark.unit
def test_feedforward_is_clipped_to_the_limits_by_norm():
    g = Guard(DEFAULT_PROFILE)
    s = g.apply(0.0, (0.0, 0.0, 1.0), vel=(3.0, 0.0, 4.0), acc=(0.0, 0.0, 16.0))
    assert s.vel == pytest.approx((0.6, 0.0, 0.8)) and s.acc == pytest.approx((0.0, 0.0, 8.0))
    assert s.clamped and s.pos == (0.0, 0.0, 1.0)


@pytest.mark.unit
def test_guarded_setpoint_is_made_only_by_the_guard():
    with pytest.raises(TypeError, match="only by safety.guard.Guard"):
        GuardedSetpoint(0.0, (0.0, 0.0, 1.0), None, None, 0.0, False)
    sp = Guard(DEFAULT_PROFILE).apply(0.0, (0.0, 0.0, 1.0))
    with pytest.raises(TypeError, match="only by safety.guard.Guard"):
        dataclasses.replace(sp, pos=(0.0, 0.0, 9.0))  # no editing a guarded setpoint into the wall
    assert dataclasses.asdict(sp)["pos"] == (0.0, 0.0, 1.0)
    assert pickle.loads(pickle.dumps(sp)) == sp
    with pytest.raises(TypeError, match="only by safety.guard.Guard"):
        GuardedPath(np.zeros(1), np.zeros((1, 3)), None, None, np.zeros(1, bool), np.zeros(1, bool), GuardStats())


@pytest.mark.unit
def test_reset_starts_a_new_run():
    g = Guard(DEFAULT_PROFILE)
    g.apply(0.0, (0.0, 0.0, 5.0))
    g.reset()
    assert g.stats.breaches == 0
    assert g.apply(0.0, (0.5, 0.0, 1.0)).pos == (0.5, 0.0, 1.0)  # no predecessor: only clamped


@pytest.mark.unit
def test_guarded_path_arrays_are_read_only():
    out = Guard(DEFAULT_PROFILE).apply_path([0.0, 0.1], [[0, 0, 1], [0, 0, 1]])
    with pytest.raises(ValueError):
        out.pos[0, 0] = 3.0


@pytest.mark.sim
@settings(max_examples=80, deadline=None)
@given(profiles(), st.floats(0.5, 30.0), st.floats(0.002, 0.1), st.integers(2, 200),
       st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)))
def test_any_path_within_the_limits_passes_bit_for_bit(profile, omega, dt, n, direction):
    """origin + A (1 - cos wt): starts at rest, speed <= |A| w, acceleration <= |A| w^2 (uniform dt)."""
    d = np.array(direction)
    if np.linalg.norm(d) < 1e-3:
        d = np.array([0.0, 0.0, 1.0])
    d /= np.linalg.norm(d)
    origin = np.array(profile.placement.origin)
    lo, hi = inner(profile)
    room = min(((hi[i] - origin[i]) if d[i] > 0 else (origin[i] - lo[i])) / abs(d[i]) for i in range(3) if abs(d[i]) > 1e-12)
    amp = 0.99 * min(profile.limits.max_speed / omega, profile.limits.max_accel / omega**2, room / 2.0)
    t = np.arange(n) * dt
    pos = origin + amp * (1.0 - np.cos(omega * t))[:, None] * d
    pos = np.clip(pos, lo, hi)  # rounding at a face must not count as a breach
    out = Guard(profile).apply_path(t, pos)
    assert np.array_equal(out.pos, pos) and out.stats.clamped == 0
