"""The one conversion between the project's z-up lab frame and MAVLink's LOCAL_NED.

Lab frame: x forward, y left, z up (ROS/ENU-like). MAVLink LOCAL_NED as PX4
and MAVROS use it with ENU: (x, y, z)_ned = (y, x, -z)_zup. The map is its own
inverse. Yaw: NED yaw is measured from north (x_ned) towards east (y_ned);
with x_ned = y_zup, yaw_ned = pi/2 - yaw_zup. Nothing else in the tree
converts frames or reads Euler angles off a quaternion; every MAVLink boundary
calls these. (The numba-compiled controllers keep their own scalar copies of
the yaw formula: they cannot call Python from the 1 kHz kernel.)
"""

from __future__ import annotations

import math

# A 3-vector (m, m/s, m/s^2 or rad, as the name says) as a plain tuple: the 1 kHz loop stays free of
# numpy on 3-vectors. The one definition for firmware_model, mocap_bridge and hil; safety, which
# may not import firmware_model, has its own in safety.profile.
Vec3 = tuple[float, float, float]


def zup_to_ned(x: float, y: float, z: float) -> Vec3:
    """Return the NED (north, east, down) components of a z-up lab vector (m or m/s)."""
    return (y, x, -z)


def ned_to_zup(n: float, e: float, d: float) -> Vec3:
    """Return the z-up lab components of a NED vector (m or m/s)."""
    return (e, n, -d)


def _wrap_pi(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def yaw_zup_to_ned(yaw: float) -> float:
    """Return the NED yaw (rad, from north towards east) of a z-up yaw (rad, from x towards y)."""
    return _wrap_pi(math.pi / 2.0 - yaw)


def yaw_ned_to_zup(yaw: float) -> float:
    """Return the z-up yaw (rad) of a NED yaw (rad)."""
    return _wrap_pi(math.pi / 2.0 - yaw)


Quat = tuple[float, float, float, float]


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


_S = math.sqrt(0.5)
_Q_ENU_TO_NED = (0.0, _S, _S, 0.0)  # pi about the (1, 1, 0)/sqrt2 axis: swaps x, y and flips z
_Q_FLU_TO_FRD = (0.0, 1.0, 0.0, 0.0)  # pi about body x


def quat_zup_to_ned(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Return the NED/FRD attitude quaternion (w, x, y, z) of a z-up/FLU body attitude."""
    q = _qmul(_qmul(_Q_ENU_TO_NED, (w, x, y, z)), _Q_FLU_TO_FRD)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def quat_ned_to_zup(w: float, x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """Return the z-up/FLU attitude quaternion (w, x, y, z) of a NED/FRD attitude.

    Both fixed rotations are half-turns, so the inverse map has the same form.
    """
    return quat_zup_to_ned(w, x, y, z)


def body_rates_flu_to_frd(p: float, q: float, r: float) -> tuple[float, float, float]:
    """Return FRD body rates (rad/s) of FLU body rates: the half-turn about body x of ``quat_zup_to_ned``."""
    return (p, -q, -r)


def yaw_rate_ned_to_zup(yaw_rate: float) -> float:
    """Return the z-up yaw rate (rad/s) of a NED yaw rate: yaw_zup = pi/2 - yaw_ned, so the rates are opposite."""
    return -yaw_rate


def euler_zyx(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Return (roll, pitch, yaw) in rad, ZYX convention, of a unit attitude quaternion (any frame pair)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_of_quat(w: float, x: float, y: float, z: float) -> float:
    """Return the heading (rad, ZYX yaw) of a unit attitude quaternion: z-up yaw of a z-up/FLU attitude."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_of_yaw(yaw: float) -> Quat:
    """Return the attitude quaternion (w, x, y, z) of a level heading ``yaw`` (rad, about z; z-up frame)."""
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def quat_matrix(w: float, x: float, y: float, z: float) -> tuple[tuple[float, float, float], ...]:
    """Return the rotation matrix (rows) of a unit quaternion: body -> world, in whatever frame pair it carries."""
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """Return ``q v q*``: vector ``v`` (body) expressed in the world frame of attitude ``q`` (w, x, y, z)."""
    r = quat_matrix(*q)
    return (r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2])
