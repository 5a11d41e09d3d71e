"""The bridge's direct state formatting writes exactly the bytes of the generic JSON state codec.

``kickflight/<vehicle>/state`` is formatted per sample without ``json.dumps`` (mocap_bridge/bridge.py,
``_fast_state_doc``); a recorder parses it, so it must not drift from ``firmware_model.wire.pose.encode_state``:
same keys in the same order, the same float text (``float.__repr__``), the same escaping of the body name,
and the same refusal of non-finite values.
"""

import json
import math
import random

import pytest

from mocap_bridge.bridge import Bridge, Route, _Body, _fast_state_doc
from mocap_bridge.track import TrackEstimate, TrackStatus

pytestmark = pytest.mark.unit

_ODD_FLOATS = (0.0, -0.0, 1.0, -1.0, 1e16, 1e22, 1e-7, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
               0.1, 1 / 3, -123456.789, 123456789012345.67)


def _body(name):
    # the formatting reads only the route and the cached name; no links or publishers needed
    return _Body(Route(name, "udpout:127.0.0.1:1"), track=None, link=None, state_pub=None)


def _estimates(n, rng):
    statuses = list(TrackStatus)
    for k in range(n):
        def num(k=k):  # k bound: each call belongs to this iteration's estimate
            return rng.choice(_ODD_FLOATS) if k % 3 == 0 else rng.uniform(-10, 10) * 10 ** rng.randint(-12, 6)

        cov = tuple(tuple(num() for _ in range(3)) for _ in range(3))
        yield TrackEstimate(t=abs(num()), pos=(num(), num(), num()), vel=(num(), num(), num()),
                            quat=(1.0, 0.0, 0.0, 0.0), pos_cov=cov, vel_cov=cov[::-1],
                            status=statuses[k % len(statuses)], age_s=abs(num()), accepted=bool(k % 2),
                            reset_counter=k % 300, quality=k % 101)


@pytest.mark.parametrize("name", ["cf1", 'b"0\\é', "机体/7"])
def test_state_payload_is_byte_identical_to_the_json_codec(name):
    body = _body(name)
    rng = random.Random(5)
    for est in _estimates(2000, rng):
        wall = rng.uniform(0, 2e9)
        fast = _fast_state_doc(body, est, wall)
        assert fast == Bridge._state_doc(body, est, wall)
        doc = json.loads(fast)
        assert doc["body"] == name and doc["status"] == est.status.value and doc["pos"] == list(est.pos)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_non_finite_state_is_refused_as_the_json_codec_refuses_it(bad):
    body = _body("cf1")
    est = next(_estimates(1, random.Random(1)))
    est = TrackEstimate(**{**vars(est), "vel": (0.0, bad, 0.0)})
    with pytest.raises(ValueError):
        Bridge._state_doc(body, est, 1.0)
    with pytest.raises(ValueError):
        _fast_state_doc(body, est, 1.0)


def test_integer_and_bool_fields_are_written_as_the_json_codec_writes_them():
    body = _body("cf1")
    est = next(_estimates(1, random.Random(2)))
    for change in ({"pos": (0, 1, 2)}, {"quality": True}, {"age_s": 0}, {"t": False}):
        odd = TrackEstimate(**{**vars(est), **change})
        assert _fast_state_doc(body, odd, 3.5) == Bridge._state_doc(body, odd, 3.5)


def test_a_tracks_own_estimates_are_byte_identical_to_the_json_codec():
    # a track's covariances hold one float object three times on each diagonal, which the formatting writes
    # once (tracking, coasting and re-acquired estimates, and the -0.0 of a velocity that crossed zero)
    from firmware_model.wire.pose import PoseSample
    from mocap_bridge.track import Track

    body, track, rng = _body("cf1"), Track(), random.Random(9)
    seen = set()
    for k in range(600):
        t = k / 360.0 + (0.5 if k >= 400 else 0.0)  # a gap: the track is lost and started again
        pos = (rng.gauss(0, 5e-4), -0.0 if k % 50 == 0 else rng.gauss(0, 5e-4), 1.0)
        est = track.update(PoseSample(t, pos, (1.0, 0.0, 0.0, 0.0)))
        for e in (est, track.predict(t + 0.004)):
            seen.add(e.status)
            assert _fast_state_doc(body, e, 1798000000.5 + k) == Bridge._state_doc(body, e, 1798000000.5 + k)
    assert seen >= {TrackStatus.ACQUIRING, TrackStatus.TRACKING, TrackStatus.COASTING}
