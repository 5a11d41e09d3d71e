"""The pose feed over a real zenoh session on loopback: good samples reach the session, bad payloads are counted."""

from __future__ import annotations

import time

import pytest

from hil.live.feed import PoseFeed
from hil.live.stream import PoseInfo, PoseSample, StreamState, open_pose_session

pytestmark = [pytest.mark.integration]


def _until(cond, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


def test_feed_delivers_samples_counts_bad_payloads_and_sees_the_end(instance):
    src = open_pose_session("source", instance, None)
    dst = open_pose_session("live", instance, None)
    try:
        feed = PoseFeed(dst, "infant1", "ankle_left")
        feed.start()
        pub = src.declare_publisher("pose/infant1/ankle_left")
        info = src.declare_publisher("pose/infant1/info")
        assert _until(lambda: pub.matching_status.matching)
        info.put(PoseInfo(fps=30.0, source="test", units="px", m_per_px=0.001).encode())
        pub.put(b'{"t": 1.0, "frame": 0, "x": 1, "y": 2}')  # no confidence: refused
        pub.put(PoseSample(t=1.0, frame=1, x=100.0, y=50.0, confidence=0.9).encode())
        got = feed.get(10.0)
        assert got is not None and got.sample.frame == 1 and got.wall <= time.monotonic()
        assert _until(lambda: feed.info is not None) and feed.info.metres(got.sample) == pytest.approx((0.1, -0.05))
        assert _until(lambda: feed.bad == 1) and "confidence" in feed.first_error
        info.put(PoseInfo(fps=30.0, source="test", state=StreamState.END).encode())
        assert feed.ended.wait(10.0)
        feed.close()
    finally:
        dst.close()
        src.close()
