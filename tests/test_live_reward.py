"""The reward bob: it moves on the kick's own setpoint, the guard passes it unchanged, the vehicle answers fast."""

import math

import numpy as np
import pytest

from hil.live.kicks import Kick
from hil.live.reward import Reward, RewardParams
from safety.guard import Guard
from safety.profile import DEFAULT_PROFILE
from trajectories.errors import InputError

ORIGIN = (0.0, 0.0, 1.0)
FPS = 29.97


def _kick(speed: float) -> Kick:
    return Kick(onset_s=0.0, detected_s=0.1, peak_s=0.1, amplitude_m=0.05, speed=speed)


def _stream(speed: float, seed: int = 3) -> tuple[np.ndarray, np.ndarray, float]:
    """Return (t, pos, kick time): a reward rule's targets at a jittered camera rate around one kick at 3 s."""
    t, pos, _, _, t_kick = _stream_ff(speed, seed)
    return t, pos, t_kick


def _stream_ff(speed: float, seed: int = 3):
    """Return (t, pos, vel, acc, kick time): as ``_stream``, with the rule's feedforward."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.full(180, 1.0 / FPS) + rng.normal(0.0, 0.003, 180))
    t -= t[0]
    k0 = int(np.searchsorted(t, 3.0))
    r = Reward(ORIGIN, fence_top=1.9)
    pos, vel, acc = [], [], []
    for k, now in enumerate(t):
        if k == k0:
            assert r.on_kick(float(now), _kick(speed)).outcome == "flown"
        r.tick(float(now))
        pos.append(r.target(float(now), ORIGIN, ORIGIN, None))
        v, a = r.feedforward(float(now))
        vel.append(v)
        acc.append(a)
    return t, np.asarray(pos), np.asarray(vel), np.asarray(acc), float(t[k0])


@pytest.mark.unit
def test_the_kicks_own_setpoint_already_moves_the_robot_up():
    r = Reward(ORIGIN, fence_top=1.9)
    r.on_kick(10.0, _kick(0.2))
    first = r.target(10.0, ORIGIN, ORIGIN, None)
    assert first[2] > ORIGIN[2] + 0.001
    assert first[:2] == ORIGIN[:2]


@pytest.mark.unit
@pytest.mark.parametrize("speed", [0.0, 0.2, 2.0])  # the gentlest, a middling and the highest bob
def test_guard_passes_every_bob_unchanged_on_a_jittered_clock(speed):
    t, pos, _ = _stream(speed)
    g = Guard(DEFAULT_PROFILE)
    path = g.apply_path(t, pos)
    assert path.stats.clamped == 0
    assert np.ptp(pos[:, 2]) == pytest.approx(RewardParams().height(_kick(speed)))


@pytest.mark.unit
def test_bob_is_continuous_and_back_at_the_origin_when_it_ends():
    p = RewardParams()
    h = p.max_height_m
    s = np.linspace(-0.1, p.duration_s + 0.1, 4001)
    z = np.array([p.offset(float(v), h) for v in s])
    assert np.max(np.abs(np.diff(z))) / (s[1] - s[0]) <= p.speed_mps * (1 + 1e-6)
    assert z.max() == pytest.approx(h)
    assert z[0] == 0.0 and z[-1] == 0.0


@pytest.mark.unit
def test_a_duration_too_short_for_the_highest_bob_is_refused():
    with pytest.raises(InputError, match=r"\[reward\] duration_s"):
        RewardParams(duration_s=0.5)
    with pytest.raises(InputError, match=r"\[reward\] accel_mps2"):
        RewardParams(accel_mps2=math.nan)


@pytest.mark.sim
def test_vehicle_is_5mm_up_within_six_frames_of_the_kick_and_nearly_reaches_the_gentlest_bob():
    from hil.batch.simulate import simulate_plan
    from hil.replay.plan import Plan

    t, pos, t_kick = _stream(0.0)
    flown = simulate_plan(Plan(t=t, pos=pos, vel=None, acc=None, ref=pos, fps=FPS), DEFAULT_PROFILE, "mellinger")
    z = flown.pos[:, 2]
    k0 = int(np.searchsorted(t, t_kick))
    up = np.flatnonzero(z[k0:] > z[k0] + 0.005)
    assert up.size and up[0] <= 6  # the smooth sin^2 bob of before took 8 frames here
    assert z.max() - z[k0] >= 0.8 * RewardParams().min_height_m


@pytest.mark.unit
def test_the_bobs_velocity_and_acceleration_are_the_derivatives_of_its_height():
    p = RewardParams()
    for h in (p.min_height_m, p.max_height_m):  # below and at the speed cap
        s = np.linspace(0.0, p.duration_s, 8001)
        z, vz, az = np.array([p.motion(float(v), h) for v in s]).T
        ds = s[1] - s[0]
        assert np.max(np.abs(np.gradient(z, ds) - vz)) < 0.01  # m/s (the kinks of the profile aside)
        assert np.allclose(np.cumsum(az) * ds, vz, atol=0.02)
        assert np.max(np.abs(az)) == pytest.approx(p.accel_mps2)


@pytest.mark.sim
def test_with_the_bobs_feedforward_the_vehicle_is_5mm_up_sooner_than_on_its_position_alone():
    """The reward's setpoints carry the bob's velocity and acceleration (hil.live.session sends them).

    In-process mellinger, the gentlest kick: 5 mm up 6 frames after the kick's setpoint on the position alone
    (as hil live flew before), 2 with the feedforward; lee 10 and 2. pid's position loop does not use them
    (crazyflie-firmware position_controller_pid.c): the same 7 frames either way.
    """
    from hil.batch.simulate import simulate_plan
    from hil.replay.plan import Plan

    t, pos, vel, acc, t_kick = _stream_ff(0.0)
    k0 = int(np.searchsorted(t, t_kick))
    frames = {}
    for ff in (False, True):
        plan = Plan(t=t, pos=pos, vel=vel if ff else None, acc=acc if ff else None, ref=pos, fps=FPS)
        z = simulate_plan(plan, DEFAULT_PROFILE, "mellinger").pos[:, 2]
        up = np.flatnonzero(z[k0:] > z[k0] + 0.005)
        assert up.size
        frames[ff] = int(up[0])
        assert z.max() - z[k0] >= 0.8 * RewardParams().min_height_m
    assert frames[True] <= 3 and frames[True] < frames[False], frames
