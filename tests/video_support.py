"""Render a test video: an ArUco marker moved along a bundled trial, written with cv2.VideoWriter."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from trajectories import load_trajectory

WIDTH, HEIGHT = 640, 480
MARKER_ID = 7
MARKER_SIZE_M = 0.04  # m
SIDE_PX = 48  # px: the marker's side in the image (0.83 mm per pixel: the trial's range fits in the frame)
M_PER_PX = MARKER_SIZE_M / SIDE_PX


def render(path: Path, trial: str = "S7-T2", frames: int | None = None) -> np.ndarray:
    """Write the video; return the true marker centres (N, 2) in metres, x right and y up from the image centre."""
    import cv2  # OpenCV: only the video tests need it

    tr = load_trajectory(trial)
    n = tr.n if frames is None else min(frames, tr.n)
    fourcc = cv2.VideoWriter_fourcc(*"MJPG")
    out = cv2.VideoWriter(str(path), fourcc, float(tr.fps), (WIDTH, HEIGHT))
    assert out.isOpened(), "cv2.VideoWriter cannot write MJPG"
    quiet = 20  # px of white around the marker: ArUco needs its quiet zone
    tile = np.full((SIDE_PX + 2 * quiet, SIDE_PX + 2 * quiet), 255, np.uint8)
    tile[quiet:quiet + SIDE_PX, quiet:quiet + SIDE_PX] = cv2.aruco.generateImageMarker(
        cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), MARKER_ID, SIDE_PX)
    truth = np.zeros((n, 2))
    mid_x, mid_z = (tr.x.min() + tr.x.max()) / 2, (tr.z.min() + tr.z.max()) / 2  # the path centred in the frame
    for k in range(n):
        # the ankle's path (m) around the image centre, scaled to pixels; sub-pixel placement by warpAffine
        cx = WIDTH / 2 + (tr.x[k] - mid_x) / M_PER_PX
        cy = HEIGHT / 2 - (tr.z[k] - mid_z) / M_PER_PX
        h = tile.shape[0] / 2
        # warpAffine maps the tile's pixel centres: its centre point (h - 0.5) lands on (cx - 0.5, cy - 0.5)
        shift = np.float32([[1, 0, cx - h], [0, 1, cy - h]])
        img = cv2.warpAffine(tile, shift, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR, borderValue=255)
        out.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        truth[k] = ((cx - WIDTH / 2) * M_PER_PX, -(cy - HEIGHT / 2) * M_PER_PX)
    out.release()
    return truth
