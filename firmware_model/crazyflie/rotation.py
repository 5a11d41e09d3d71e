"""Attitude quaternion -> rotation matrix, compiled: the one conversion the dynamics and the geometric controllers
share.

Quaternions are (w, x, y, z), unit, body -> lab (z-up), as the state
(dynamics.X_Q*) and the estimate (estimate.E_Q*) hold them. The matrix is the
standard one (e.g. math3d.h quat2rotmat in crazyflie-firmware); its columns
are the body axes in the lab frame, so column 2 (r02, r12, r22) is z_body.
"""

from __future__ import annotations

from firmware_model.crazyflie.compiled import cached_kernel


@cached_kernel
def quat_to_rotation(qw, qx, qy, qz):
    """Return the body->lab rotation matrix of the unit quaternion (qw, qx, qy, qz) as (r00, r01, ..., r22),
    row-major."""
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qz * qw)
    r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    return r00, r01, r02, r10, r11, r12, r20, r21, r22
