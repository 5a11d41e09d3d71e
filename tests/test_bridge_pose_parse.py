"""The pose parser's fast path accepts, refuses and normalises exactly as the general checks do.

``firmware_model.wire.pose.parse_pose`` takes a shortcut for all-float payloads (what every publisher
sends, at 3,600 poses/s for ten bodies at 360 Hz); ``_reference_parse`` below is the parser as it was
before the shortcut. Both must agree on every payload: same sample, bit for bit, or both refuse it.
"""

import json
import math
import random

import pytest

from firmware_model.wire.pose import MalformedPose, PoseSample, encode_pose, parse_pose

pytestmark = pytest.mark.unit


def _reference_parse(payload: bytes) -> PoseSample:
    try:
        doc = json.loads(payload.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise MalformedPose(f"not JSON: {str(exc)[:60]}") from None
    if not isinstance(doc, dict):
        raise MalformedPose("not a JSON object")
    t = doc.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(float(t)):
        raise MalformedPose("'t': need a finite number")

    def finite_list(key, n):
        value = doc.get(key)
        if not isinstance(value, list) or len(value) != n:
            raise MalformedPose(f"{key!r}: need a list of {n} numbers")
        out = []
        for v in value:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise MalformedPose(f"{key!r}: bad")
            out.append(float(v))
        return tuple(out)

    pos, quat = finite_list("pos", 3), finite_list("quat", 4)
    w, x, y, z = quat
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not 0.9 < norm < 1.1:
        raise MalformedPose("'quat': norm is not 1")
    return PoseSample(float(t), pos, tuple(q / norm for q in quat))


def _outcome(parse, payload):
    try:
        return parse(payload)
    except MalformedPose:
        return "refused"


def _unit_quat(rng):
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q)) * rng.uniform(0.95, 1.05)  # publishers round: near unit, not exactly
    return [v / n for v in q]


def test_float_poses_parse_bit_for_bit_as_the_general_checks_do():
    rng = random.Random(4)
    for _ in range(3000):
        payload = encode_pose(rng.uniform(0, 1e5), [rng.uniform(-5, 5) for _ in range(3)], _unit_quat(rng))
        fast = parse_pose(payload)
        assert fast == _reference_parse(payload)
        assert all(type(v) is float for v in (fast.t, *fast.pos, *fast.quat))


ODD = [
    '{"t": 1, "pos": [0, 0, 1], "quat": [1, 0, 0, 0]}',  # integers: the general path, same floats
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0], "extra": "kept out"}',
    '{"t": 1.5, "pos": [0.1, 0.2, NaN], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": Infinity, "pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [0.1, -Infinity, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [1e308, 1e308, 1e308], "quat": [1.0, 0.0, 0.0, 0.0]}',  # finite, but the sum overflows
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3], "quat": [2.0, 0.0, 0.0, 0.0]}',  # far from unit
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3], "quat": [0.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [0.1, 0.2], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3, 0.4], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [0.1, true, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": true, "pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": "1.5", "pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": "0.1,0.2,0.3", "quat": [1.0, 0.0, 0.0, 0.0]}',
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3]}',
    '{"pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]}',
    '[1.5, [0.1, 0.2, 0.3], [1.0, 0.0, 0.0, 0.0]]',
    '{"t": 1.5, "pos": [0.1, 0.2, 0.3], "quat": [1.0, 0.0, 0.0, 0.0]} trailing',
    '',
]


@pytest.mark.parametrize("text", ODD)
def test_odd_payloads_get_the_same_verdict_on_both_paths(text):
    payload = text.encode()
    assert _outcome(parse_pose, payload) == _outcome(_reference_parse, payload)


def test_refusals_still_happen_on_the_fast_path_inputs():
    # the control: these are float payloads the shortcut looks at first; each must still be refused
    for text in ODD[2:8]:
        if "1e308" in text:
            continue  # finite values: accepted by both paths
        with pytest.raises(MalformedPose):
            parse_pose(text.encode())
