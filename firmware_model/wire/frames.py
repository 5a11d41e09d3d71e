"""The one conversion between the project's z-up lab frame and MAVLink's LOCAL_NED.

Lab frame: x forward, y left, z up (ROS/ENU-like). MAVLink LOCAL_NED as PX4
and MAVROS use it with ENU: (x, y, z)_ned = (y, x, -z)_zup. The map is its own
inverse. Yaw: NED yaw is measured from north (x_ned) towards east (y_ned);
with x_ned = y_zup, yaw_ned = pi/2 - yaw_zup. Nothing else in the tree
converts frames; every MAVLink boundary calls these.
"""

from __future__ import annotations

import math


def zup_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Return the NED (north, east, down) components of a z-up lab vector (m or m/s)."""
    return (y, x, -z)


def ned_to_zup(n: float, e: float, d: float) -> tuple[float, float, float]:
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


def _qmul(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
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
