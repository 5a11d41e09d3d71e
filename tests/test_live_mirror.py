"""The mirror as `hil live` flies it: the predicted ankle, z with its feedforward, on the in-process vehicle.

The setpoints are built sample by sample as `hil.live.session.LiveSession` builds them (pipeline, placement,
`Mirror.target`, `Mirror.feedforward`) from a replayed camera, then flown through the guard on the emulated
flight stack and scored against the true ankle at each setpoint's instant.
"""

import math

import numpy as np
import pytest

from hil.live.pipeline import FEEDFORWARD_AXES, AnkleFilter, Placement, mirror_delay
from hil.live.replay_source import ReplayOptions, plan_frames
from hil.live.rules import MIRROR_ACCEL_MPS2, Mirror, RuleName, make_rule
from hil.scoring.metrics import mse
from safety.profile import DEFAULT_PROFILE
from trajectories import load_trajectory

FPS = 29.97


def _flown(tid: str, predict: bool, controller: str = "mellinger") -> tuple[float, float, float]:
    """Return (MSE x + z, MSE x, MSE z) in m^2 of hil live's mirror of trial ``tid`` (``predict`` False: the
    ``--no-predict`` baseline, the filtered ankle on positions alone)."""
    from hil.batch.simulate import simulate_plan
    from hil.replay.plan import Plan

    plan = plan_frames(load_trajectory(tid), ReplayOptions(latency_s=0.03, jitter_s=0.003, seed=2))
    delay, ff = mirror_delay(DEFAULT_PROFILE, controller, FPS) if predict else ((0.0, 0.0), (False, False))
    scale = DEFAULT_PROFILE.placement.scale
    rule = make_rule(RuleName.MIRROR, DEFAULT_PROFILE.placement.origin, 1.9,
                     mirror_ff=(scale if ff[0] else 0.0, scale if ff[1] else 0.0),
                     mirror_accel=MIRROR_ACCEL_MPS2[controller])
    f, placement = AnkleFilter(), None
    t, pos, vel, acc, ref = [], [], [], [], []
    for k in range(plan.n):
        lat = float(plan.publish[k] - plan.t[k])
        e = f.step(float(plan.t[k]), (float(plan.x[k]), float(plan.z[k])), 1.0, (lat + delay[0], lat + delay[1]))
        if placement is None:
            placement = Placement(DEFAULT_PROFILE.placement.origin, scale, e.measured)
        now = float(plan.publish[k])
        pos.append(rule.target(now, placement.lab(e.predicted), placement.lab(e.filtered), e))
        sent = rule.feedforward(now)
        vel.append((0.0, 0.0, 0.0) if sent is None else sent[0])
        acc.append((0.0, 0.0, 0.0) if sent is None else sent[1])
        t.append(now)
        ref.append(placement.lab((float(np.interp(now, plan.t, plan.true_x)),
                                  float(np.interp(now, plan.t, plan.true_z)))))
    ts, p, r = np.asarray(t), np.asarray(pos), np.asarray(ref)
    ff_rows = any(ff)
    flown = simulate_plan(Plan(t=ts - ts[0], pos=p, vel=np.asarray(vel) if ff_rows else None,
                               acc=np.asarray(acc) if ff_rows else None, ref=r, fps=FPS),
                          DEFAULT_PROFILE, controller).pos
    ex, ez = mse(r[:, 0], flown[:, 0]), mse(r[:, 2], flown[:, 2])
    return ex + ez, ex, ez


@pytest.mark.unit
def test_mirror_sends_the_predicted_velocity_and_bounded_acceleration_on_z_alone_and_nothing_without_a_gain():
    class Est:
        predicted_velocity = (0.3, -0.2)  # m/s, camera plane
        predicted_acceleration = (4.0, -3.0)  # m/s^2

    m = Mirror((0.0, 2.0), MIRROR_ACCEL_MPS2["mellinger"])
    assert m.target(0.0, (0.1, 0.0, 1.0), (0.0, 0.0, 1.0), Est()) == (0.1, 0.0, 1.0)
    # x stays position only; z's acceleration is bounded (thrust within 10 % of the hover's)
    assert m.feedforward(0.0) == ((0.0, 0.0, -0.4), (0.0, 0.0, -1.0))
    Est.predicted_acceleration = (0.0, 0.2)
    m.target(0.0, (0.1, 0.0, 1.0), (0.0, 0.0, 1.0), Est())
    assert m.feedforward(0.0)[1] == pytest.approx((0.0, 0.0, 0.4))
    assert Mirror().feedforward(0.0) is None  # positions alone: the wire's position-only type_mask
    assert FEEDFORWARD_AXES == (False, True)


@pytest.mark.sim
def test_pid_mirror_carries_no_velocity_it_would_ignore():
    delay, ff = mirror_delay(DEFAULT_PROFILE, "pid", FPS)
    assert ff == (False, False) and delay[0] > 0.4 and delay[1] > 0.3  # pid follows positions only, late


@pytest.mark.sim
def test_mirror_with_prediction_and_z_velocity_lowers_the_error_of_following_late():
    """One run each, with and without: the error of ``--no-predict`` over hil live's mirror, in-process mellinger.

    S2-T4 and S7-T2 (of the half the mirror was tuned on) and S4-T1 (held out, the most vertical): 2.6, 1.9 and
    3.7x (z 3.7, 2.5, 3.8x). `python -m bench live --mirror` has the 13 trials: 1.67x geometric mean, where
    position-only prediction (hil live before) gave 1.26x.
    """
    ratios, z_ratios = [], []
    for tid in ("S2-T4", "S4-T1", "S7-T2"):
        base, mirror = _flown(tid, False), _flown(tid, True)
        ratios.append(base[0] / mirror[0])
        z_ratios.append(base[2] / mirror[2])
    assert math.exp(np.mean(np.log(z_ratios))) > 2.5, z_ratios  # z answers sooner with its feedforward
    assert math.exp(np.mean(np.log(ratios))) > 2.0, ratios
