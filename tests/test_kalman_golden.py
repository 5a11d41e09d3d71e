"""The Kalman estimator port (firmware_model/crazyflie/kalman.py) against the compiled firmware filter.

tests/data/kalman_golden_<tag>.npz (tools/kalman_golden.py, one per supported release) holds a
mocap + IMU stream recorded from an emulated S2-T4 flight (mocap 100 Hz, 18 ms late, a 0.4 s
dropout, positions then poses) and the position and velocity the release's own kalman_core.c,
mm_position.c and mm_pose.c computed from it, tick by tick. Target (issue 23): position within
0.1 mm, velocity within 1 mm/s, at every tick.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.kalman import MEAS_POSE, MEAS_POSITION, kalman_state, replay
from firmware_model.crazyflie.release import RELEASES

pytestmark = pytest.mark.unit

DATA = Path(__file__).parent / "data"
POS_TOL_M = 1e-4
VEL_TOL_MPS = 1e-3


def _replay(tag: str, measured_first: bool) -> tuple[np.lib.npyio.NpzFile, np.ndarray]:
    d = np.load(DATA / f"kalman_golden_{tag}.npz")
    meta = json.loads(str(d["meta"]))
    out = np.zeros((d["imu"].shape[0], 6))
    replay(kalman_state(), d["init"].astype(np.float64), d["imu"].astype(np.float64),
           d["flying"].astype(np.float64), d["meas"].astype(np.float64), meta["std_pos_m"], meta["std_quat_rad"],
           measured_first, out)
    return d, out


@pytest.mark.parametrize("tag", sorted(RELEASES))
def test_kalman_port_tracks_the_compiled_firmware_filter(tag):
    d, out = _replay(tag, RELEASES[tag].pose_residual_measured_first)
    pos_err = np.abs(out[:, :3] - d["pos"]).max()
    vel_err = np.abs(out[:, 3:] - d["vel"]).max()
    assert pos_err < POS_TOL_M, f"{tag}: position {pos_err * 1e3:.4f} mm off the compiled filter"
    assert vel_err < VEL_TOL_MPS, f"{tag}: velocity {vel_err * 1e3:.4f} mm/s off the compiled filter"


@pytest.mark.parametrize("tag", sorted(RELEASES))
def test_golden_stream_covers_positions_poses_and_a_dropout(tag):
    d = np.load(DATA / f"kalman_golden_{tag}.npz")
    kinds = d["meas"][:, 0]
    gaps = np.diff(np.flatnonzero(kinds != 0))
    assert (kinds == MEAS_POSITION).sum() > 100 and (kinds == MEAS_POSE).sum() > 100
    assert gaps.max() >= 300  # ms without mocap: the filter dead-reckons on the IMU alone
    assert (DATA / f"kalman_golden_{tag}.npz").stat().st_size < 300_000


def test_release_2023_pose_residual_order_is_its_own():
    # 2023.02's mm_pose.c multiplies the residual the other way round: flying its stream with 2026.08's order
    # lands measurably further from the compiled filter than its own order
    d, own = _replay("2023.02", False)
    _, other = _replay("2023.02", True)
    assert np.abs(own[:, :3] - d["pos"]).max() < np.abs(other[:, :3] - d["pos"]).max()


def test_estimate_model_kalman_is_refused_with_the_key_named_when_misspelt():
    with pytest.raises(Exception, match=r"lab.toml: \[estimate\].model: must be one of 'direct', 'kalman'"):
        EstimateModel.from_mapping({"model": "kalmann"}, where="lab.toml: [estimate]")
