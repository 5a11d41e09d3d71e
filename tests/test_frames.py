"""The one z-up <-> NED conversion (firmware_model.wire.frames): pinned values and round trips."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from firmware_model.wire import frames

pytestmark = pytest.mark.unit


def test_position_zup_to_ned_swaps_x_y_and_flips_z():
    assert frames.zup_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)


def test_position_ned_to_zup_is_the_inverse():
    for v in [(1.0, 2.0, 3.0), (-0.3, 0.0, 1.7)]:
        assert frames.ned_to_zup(*frames.zup_to_ned(*v)) == v


def test_hovering_one_metre_up_is_minus_one_down():
    assert frames.zup_to_ned(0.0, 0.0, 1.0)[2] == -1.0


@pytest.mark.parametrize("yaw_zup, yaw_ned", [(0.0, math.pi / 2), (math.pi / 2, 0.0), (-math.pi / 2, math.pi)])
def test_yaw_facing_lab_x_is_facing_east(yaw_zup, yaw_ned):
    got = frames.yaw_zup_to_ned(yaw_zup)
    assert math.isclose(math.cos(got), math.cos(yaw_ned), abs_tol=1e-12)
    assert math.isclose(math.sin(got), math.sin(yaw_ned), abs_tol=1e-12)
    assert math.isclose(frames.yaw_ned_to_zup(got), math.atan2(math.sin(yaw_zup), math.cos(yaw_zup)), abs_tol=1e-12)


@pytest.mark.parametrize("euler", [(0.0, 0.0, 0.0), (0.3, 0.2, 0.1), (-2.5, -0.4, 0.7)])
def test_attitude_quaternion_maps_body_vectors_consistently(euler):
    r = Rotation.from_euler("ZYX", euler)  # z-up lab, FLU body
    x, y, z, w = r.as_quat()
    qn = frames.quat_zup_to_ned(w, x, y, z)
    rn = Rotation.from_quat([qn[1], qn[2], qn[3], qn[0]])  # NED, FRD body
    v_flu = np.array([0.5, -0.2, 0.7])
    v_frd = v_flu * np.array([1.0, -1.0, -1.0])
    np.testing.assert_allclose(rn.apply(v_frd), frames.zup_to_ned(*r.apply(v_flu)), atol=1e-12)
    # yaw in the quaternion agrees with the scalar yaw conversion
    yaw_ned = rn.as_euler("ZYX")[0]
    expected = frames.yaw_zup_to_ned(euler[0])
    assert math.isclose(math.cos(yaw_ned - expected), 1.0, abs_tol=1e-9)
    back = frames.quat_ned_to_zup(*qn)
    np.testing.assert_allclose(np.abs(np.dot(back, (w, x, y, z))), 1.0, atol=1e-12)


def test_body_rates_flip_pitch_and_yaw_into_frd():
    assert frames.body_rates_flu_to_frd(0.1, 0.2, 0.3) == (0.1, -0.2, -0.3)


def test_yaw_rate_sign_follows_the_yaw_map():
    dt = 1e-6
    yaw_ned = 0.4
    rate_ned = 0.7
    d_zup = frames.yaw_ned_to_zup(yaw_ned + rate_ned * dt) - frames.yaw_ned_to_zup(yaw_ned)
    assert math.isclose(d_zup / dt, frames.yaw_rate_ned_to_zup(rate_ned), rel_tol=1e-6)


@pytest.mark.parametrize("yaw", [0.0, 0.4, -2.0, math.pi])
def test_a_level_heading_quaternion_points_body_x_along_the_yaw(yaw):
    q = frames.quat_of_yaw(yaw)
    x_world = frames.quat_rotate(q, (1.0, 0.0, 0.0))
    assert np.allclose(x_world, (math.cos(yaw), math.sin(yaw), 0.0), atol=1e-12)
    assert math.isclose(math.cos(frames.yaw_of_quat(*q) - yaw), 1.0)
