"""Placement of a trajectory in the lab, and the geofence box arithmetic."""

import numpy as np
import pytest

from safety.geofence import Geofence
from safety.placement import place, place_smoothed
from safety.profile import DEFAULT_PROFILE, profile_from_mapping
from trajectories import Trajectory
from trajectories.smoothing import smooth

pytestmark = pytest.mark.unit

LAB = profile_from_mapping({"placement": {"origin": [0.2, -0.3, 1.1], "scale": 2.0}})


def traj():
    t = np.arange(5) / 30.0
    return Trajectory(t, [0.10, 0.11, 0.13, 0.12, 0.10], [-0.05, -0.04, -0.02, -0.05, -0.06], 30.0, "T", "test")


def test_first_sample_lands_on_the_origin_and_x_z_map_to_lab_x_z():
    p = place(traj(), LAB)
    assert p.pos[0] == pytest.approx((0.2, -0.3, 1.1))
    assert np.all(p.pos[:, 1] == -0.3)  # y stays at the origin's y
    assert p.pos[2] == pytest.approx((0.2 + 2 * 0.03, -0.3, 1.1 + 2 * 0.03))  # scale multiplies displacements
    assert np.array_equal(p.t, traj().t) and p.vel is None


def test_placed_smoothed_path_scales_velocity_and_acceleration_without_offset():
    tr = Trajectory(np.arange(60) / 30.0, 0.05 * np.sin(np.arange(60) / 10.0), 0.02 * np.arange(60) / 60.0, 30.0, "S", "test")
    sm = smooth(tr)
    p = place_smoothed(sm, LAB)
    assert p.pos[0] == pytest.approx((0.2, -0.3, 1.1))
    assert p.vel[:, 0] == pytest.approx(2.0 * sm.vx) and p.vel[:, 2] == pytest.approx(2.0 * sm.vz)
    assert p.acc[:, 0] == pytest.approx(2.0 * sm.ax) and np.all(p.acc[:, 1] == 0.0)


def test_geofence_inner_and_outer_boxes():
    inner, outer = Geofence.inner(DEFAULT_PROFILE), Geofence.outer(DEFAULT_PROFILE)
    assert inner.contains((0.9, -0.9, 1.9)) and not inner.contains((0.95, 0.0, 1.0))
    assert outer.contains((0.95, 0.0, 1.0)) and not outer.contains((0.0, 0.0, float("nan")))
    assert inner.clamp((5.0, -5.0, 1.0)) == pytest.approx((0.9, -0.9, 1.0))
    assert inner.distance_to_boundary((0.0, 0.0, 1.0)) == pytest.approx(0.7)  # z: 1.0 - 0.3
    assert inner.distance_to_boundary((1.2, 0.0, 2.3)) == pytest.approx(-0.5)  # 3-4-5 outside the corner edge


def test_geofence_path_versions_agree_with_the_scalar_ones():
    rng = np.random.default_rng(3)
    pts = rng.uniform(-2, 3, (200, 3))
    box = Geofence.inner(DEFAULT_PROFILE)
    assert np.array_equal(box.contains_path(pts), [box.contains(p) for p in pts])
    assert np.allclose(box.clamp_path(pts), [box.clamp(p) for p in pts])
    assert np.allclose(box.distance_path(pts), [box.distance_to_boundary(p) for p in pts])
