"""`hil pose video`: an ArUco marker (a sock marker, a common lab shortcut) tracked in a video or a camera.

Each frame: grey, ``cv2.aruco.ArucoDetector.detectMarkers``, the marker
``ID``'s four corners; its centre is the sample, its mean side in pixels
against the known ``--marker-size`` gives metres per pixel (the running
median over the detections so far: one noisy side does not rescale the
path). Samples are published in metres in the camera plane (x right, y up,
from the image's centre, near the optical axis: a scale error then grows
from the middle of the frame, not from a corner), with confidence 1; a frame without the
marker publishes nothing (a dropped frame for `hil live`).

A file is paced at its frame rate, as the camera that recorded it
(``pace=False``: as fast as it decodes, for measuring the tracker); a device
(``/dev/videoN``) is its own clock. Capture times are CLOCK_MONOTONIC.
"""

from __future__ import annotations

import math
import re
import statistics
import time
from dataclasses import dataclass
from typing import Callable, Iterator

from hil.live.stream import PoseInfo, PoseSample, StreamState, info_key, sample_key
from trajectories.errors import InputError

DICTIONARY = "DICT_4X4_50"  # the default: small, robust at a sock's size and a camera's distance


def _cv2():
    # imported here: OpenCV is a heavy native library only `hil pose video` needs
    import cv2

    return cv2


@dataclass(frozen=True)
class MarkerSpec:
    """Which marker to track and its size."""

    marker_id: int
    size_m: float  # m, side of the black square
    dictionary: str = DICTIONARY


def parse_marker(text: str, size_m: float, dictionary: str = DICTIONARY) -> MarkerSpec:
    """Return the MarkerSpec of ``--marker aruco:ID --marker-size M``; InputError naming the option."""
    m = re.fullmatch(r"aruco:(\d+)", text)
    if not m:
        raise InputError(f"--marker {text!r}: must be aruco:ID (e.g. aruco:7)")
    if not (math.isfinite(size_m) and 0.001 <= size_m <= 1.0):
        raise InputError(f"--marker-size {size_m:g}: must be within 0.001..1 m")
    cv2 = _cv2()
    if not dictionary.startswith("DICT_") or not hasattr(cv2.aruco, dictionary):
        raise InputError(f"--dictionary {dictionary!r}: not an OpenCV ArUco dictionary (e.g. {DICTIONARY})")
    return MarkerSpec(int(m.group(1)), float(size_m), dictionary)


@dataclass(frozen=True)
class Detection:
    """The marker in one frame."""

    frame: int
    t: float  # s, capture time (monotonic)
    x: float  # m, right of the image's centre
    y: float  # m, up from the image's centre
    centre_px: tuple[float, float]  # px (x right, y down)
    side_px: float  # px, mean side of the marker
    detect_s: float  # s, wall time of the detection


def open_capture(source: str):
    """Return an opened cv2.VideoCapture of a file or /dev/videoN; InputError naming it otherwise."""
    cv2 = _cv2()
    m = re.fullmatch(r"/dev/video(\d+)", source)
    cap = cv2.VideoCapture(int(m.group(1)) if m else source)
    if not cap.isOpened():
        raise InputError(f"{source}: cannot open as a video file or camera")
    return cap


def track(source: str, spec: MarkerSpec, *, fps: float | None = None, pace: bool = True,
          clock: Callable[[], float] = time.monotonic, stop: Callable[[], bool] = lambda: False
          ) -> Iterator[Detection | int]:
    """Yield a Detection per frame where the marker is seen, the frame index where it is not."""
    cv2 = _cv2()
    cap = open_capture(source)
    live = source.startswith("/dev/video")
    rate = fps or cap.get(cv2.CAP_PROP_FPS) or 30.0
    params = cv2.aruco.DetectorParameters()
    # sub-pixel corners: without them the sides come out 0.7 px short of 60 (1.2 %), with them 0.2-0.3 px
    # (0.5 %: 0.6 mm at 170 px from the centre; a video rendered as tests/video_support.py does)
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary)), params)
    sides: list[float] = []
    t0 = clock()
    k = 0
    try:
        while not stop():
            if not live and pace:
                _wait(t0 + k / rate, clock)
            ok, img = cap.read()
            if not ok:
                return
            t_cap = clock() if live or pace else t0 + k / rate
            start = time.perf_counter()
            grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
            ox, oy = grey.shape[1] / 2.0 - 0.5, grey.shape[0] / 2.0 - 0.5  # px, the image's centre
            corners, ids, _ = detector.detectMarkers(grey)
            hit = _find(corners, ids, spec.marker_id)
            spent = time.perf_counter() - start
            if hit is None:
                yield k
            else:
                (cx, cy), side = hit
                sides.append(side)
                mpp = spec.size_m / statistics.median(sides[-31:])
                yield Detection(k, t_cap, (cx - ox) * mpp, -(cy - oy) * mpp, (cx, cy), side, spent)
            k += 1
    finally:
        cap.release()


def _find(corners, ids, marker_id: int):
    """Return ((cx, cy), mean side) in px of ``marker_id`` among the detections, or None."""
    if ids is None:
        return None
    for c, i in zip(corners, ids.reshape(-1), strict=True):
        if int(i) == marker_id:
            p = c.reshape(4, 2)
            cx, cy = float(p[:, 0].mean()), float(p[:, 1].mean())
            side = sum(math.dist(p[j], p[(j + 1) % 4]) for j in range(4)) / 4.0
            return (cx, cy), side
    return None


def _wait(due: float, clock: Callable[[], float]) -> None:
    while (left := due - clock()) > 0:
        time.sleep(min(left, 0.02))


@dataclass
class TrackCounts:
    """What a tracking run saw."""

    frames: int = 0
    detected: int = 0
    detect_ms: list[float] | None = None  # ms per frame with the marker

    def summary(self) -> str:
        """Return one line: frames, detections, detection time p50/p99 and the rate one core sustains."""
        ms = sorted(self.detect_ms or [0.0])
        p50, p99 = ms[len(ms) // 2], ms[min(len(ms) - 1, int(0.99 * len(ms)))]
        rate = 1000.0 / p50 if p50 > 0 else float("inf")
        return (f"{self.frames} frames, marker in {self.detected}; detection p50 {p50:.2f} ms, p99 {p99:.2f} ms "
                f"({rate:.0f} fps on one core at p50)")


def publish_track(session, subject: str, keypoint: str, frames: Iterator[Detection | int], source: str,
                  fps: float, log_path: str | None = None) -> TrackCounts:
    """Publish each Detection on the pose stream (info first, end record last); return the counts."""

    pub = session.declare_publisher(sample_key(subject, keypoint))
    info_pub = session.declare_publisher(info_key(subject))
    info = PoseInfo(fps=fps, source=source)
    info_pub.put(info.encode())
    detect_ms: list[float] = []
    counts = TrackCounts(detect_ms=detect_ms)
    log = open(log_path, "w", encoding="utf-8") if log_path else None
    try:
        if log:
            log.write("frame,t,x,y,centre_x_px,centre_y_px,side_px,detect_ms\n")
        for item in frames:
            counts.frames += 1
            if isinstance(item, int):
                if log:
                    log.write(f"{item},,,,,,,\n")
                continue
            counts.detected += 1
            detect_ms.append(item.detect_s * 1000.0)
            pub.put(PoseSample(t=item.t, frame=item.frame, x=item.x, y=item.y, confidence=1.0).encode())
            if log:
                log.write(f"{item.frame},{item.t:.6f},{item.x:.6f},{item.y:.6f},{item.centre_px[0]:.3f},"
                          f"{item.centre_px[1]:.3f},{item.side_px:.3f},{item.detect_s * 1000.0:.3f}\n")
    finally:
        if log:
            log.close()
        info_pub.put(PoseInfo(fps=fps, source=source, state=StreamState.END).encode())
    return counts
