"""`hil pose video`: an ArUco marker tracked on a video the test renders itself (the marker moved along a trial)."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
from fly_support import Running, hil
from video_support import MARKER_ID, MARKER_SIZE_M, render

from hil.live.stream import decode_sample, open_pose_session
from hil.live.video_source import MarkerSpec, parse_marker, track
from trajectories.errors import InputError


@pytest.mark.unit
def test_marker_is_tracked_within_2_mm_on_the_rendered_video(tmp_path):
    video = tmp_path / "marker.avi"
    truth = render(video)
    frames = list(track(str(video), MarkerSpec(MARKER_ID, MARKER_SIZE_M), pace=False))
    seen = [f for f in frames if not isinstance(f, int)]
    assert len(frames) == truth.shape[0] and len(seen) >= 0.95 * len(frames)
    err = np.array([np.hypot(f.x - truth[f.frame, 0], f.y - truth[f.frame, 1]) for f in seen])
    assert np.percentile(err, 95) < 0.002


@pytest.mark.unit
def test_marker_options_are_refused_naming_the_option():
    with pytest.raises(InputError, match="--marker"):
        parse_marker("qr:7", 0.04)
    with pytest.raises(InputError, match="--marker-size"):
        parse_marker("aruco:7", 0.0)
    with pytest.raises(InputError, match="--dictionary"):
        parse_marker("aruco:7", 0.04, "DICT_NOPE")


@pytest.mark.integration
def test_hil_pose_video_publishes_the_marker_on_the_pose_stream(tmp_path, instance):
    video = tmp_path / "marker.avi"
    truth = render(video, frames=90)
    got: list = []
    done = threading.Event()
    session = open_pose_session("live", instance, None)
    try:
        sub = session.declare_subscriber("pose/sock/ankle", lambda s: got.append(decode_sample(
            s.payload.to_bytes(), "pose/sock/ankle")))
        info = session.declare_subscriber("pose/sock/info", lambda s: done.set()
                                          if json.loads(s.payload.to_bytes()).get("state") == "end" else None)
        with Running(hil("pose", "video", str(video), "--marker", f"aruco:{MARKER_ID}", "--marker-size",
                         str(MARKER_SIZE_M), "--key", "pose/sock/ankle", "--instance", str(instance),
                         "--wait-subscriber", "60", "--log", str(tmp_path / "track.csv"))) as src:
            code, _, stderr = src.finish(120)
        assert code == 0, stderr
        assert done.wait(5.0), "no end record"
        sub.undeclare()
        info.undeclare()
    finally:
        session.close()
    assert "detection p50" in stderr
    assert len(got) >= 85 and all(s.confidence == 1.0 for s in got)
    err = [np.hypot(s.x - truth[s.frame, 0], s.y - truth[s.frame, 1]) for s in got]
    assert np.percentile(err, 95) < 0.002
    assert np.all(np.diff([s.t for s in got]) > 0)  # capture times, in order
