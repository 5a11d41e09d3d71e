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


def lab_to_body(q, v) -> tuple[float, float, float]:
    """Return lab-frame vector ``v`` in the body frame of quaternion ``q`` (w, x, y, z): R(q)' v.

    For per-tick telemetry in plain Python: it evaluates `quat_to_rotation`'s own formula uncompiled
    (numba's ``py_func``), so a caller pays no dispatch and the matrix has one source.
    """
    r = quat_to_rotation.py_func(q[0], q[1], q[2], q[3])  # type: ignore[attr-defined]
    return (r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
            r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
            r[2] * v[0] + r[5] * v[1] + r[8] * v[2])
