"""Send track estimates to a vehicle as MAVLink ODOMETRY or VISION_POSITION_ESTIMATE, in NED.

What PX4's EKF2 fuses from an external vision/mocap system (docs.px4.io,
"Using Vision or Motion Capture Systems"): ODOMETRY with
``frame_id = MAV_FRAME_LOCAL_NED``, ``child_frame_id = MAV_FRAME_BODY_FRD``
(so the velocity is expressed in the body FRD frame),
``estimator_type = MAV_ESTIMATOR_TYPE_VISION``, or the older
VISION_POSITION_ESTIMATE (position + Euler angles). Covariances are the
upper-right triangle of the 6x6 pose (x, y, z, roll, pitch, yaw) matrix, 21
floats; entries we do not estimate (the attitude: mocap passes it through)
are NaN, which PX4 reads as "use the EKF2_EVA_NOISE parameter".

Every lab-to-NED conversion goes through ``firmware_model.wire.frames``; the
body-frame rotation of the velocity is a rotation by the attitude, not a
change of convention, and is done here.

A HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, component 197
MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY) goes out once a second so the vehicle
and ground stations see the mocap peer.
"""

from __future__ import annotations

import contextlib
import math
import os
import struct
import threading
from typing import Any

from fastcrc.crc16 import mcrf4xx as _mcrf4xx

from firmware_model.wire.frames import euler_zyx, quat_matrix, quat_zup_to_ned, zup_to_ned
from firmware_model.wire.mavlink import MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
from firmware_model.wire.vehicle_url import split_serial
from mocap_bridge.track import Mat3, TrackEstimate, Vec3
from trajectories.errors import InputError

MESSAGES = ("odometry", "vision")
SIGNING_LINK_ID = 2  # the bridge's own signing stream (the host uses 0): streams must not share timestamps

# lab -> NED is a signed permutation; read it off the one converter once (for covariances):
# NED axis i = _SIGN[i] * lab axis _PERM[i]
_COLS = tuple(zup_to_ned(*(1.0 if i == k else 0.0 for i in range(3))) for k in range(3))
_PERM = tuple(next(k for k in range(3) if _COLS[k][i] != 0.0) for i in range(3))
_SIGN = tuple(_COLS[_PERM[i]][i] for i in range(3))
if sorted(_PERM) != [0, 1, 2] or any(abs(v) != 1.0 for v in _SIGN):  # frames.py changed convention: refuse to guess
    raise ImportError("firmware_model.wire.frames.zup_to_ned is no longer a signed axis permutation")


def _cov_to_ned(c: Mat3) -> Mat3:
    # M C M^T for the signed permutation M: an index shuffle, no arithmetic beyond signs
    p0, p1, p2 = _PERM
    s0, s1, s2 = _SIGN
    r0, r1, r2 = c[p0], c[p1], c[p2]
    return ((r0[p0], s0 * s1 * r0[p1], s0 * s2 * r0[p2]),
            (s1 * s0 * r1[p0], r1[p1], s1 * s2 * r1[p2]),
            (s2 * s0 * r2[p0], s2 * s1 * r2[p1], r2[p2]))


def _rt_c_r_upper(r: tuple[Vec3, ...], c: Mat3) -> tuple[float, float, float, float, float, float]:
    """Return the upper triangle (00, 01, 02, 11, 12, 22) of R^T C R, unrolled (loops cost ~5 us per message)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = c
    # A = R^T C, a_ij = sum_k r_ki c_kj (in this order of terms, as the matrix product reads)
    a00 = r00 * c00 + r10 * c10 + r20 * c20
    a01 = r00 * c01 + r10 * c11 + r20 * c21
    a02 = r00 * c02 + r10 * c12 + r20 * c22
    a10 = r01 * c00 + r11 * c10 + r21 * c20
    a11 = r01 * c01 + r11 * c11 + r21 * c21
    a12 = r01 * c02 + r11 * c12 + r21 * c22
    a20 = r02 * c00 + r12 * c10 + r22 * c20
    a21 = r02 * c01 + r12 * c11 + r22 * c21
    a22 = r02 * c02 + r12 * c12 + r22 * c22
    # (A R)_ij = sum_k a_ik r_kj
    return (a00 * r00 + a01 * r10 + a02 * r20,
            a00 * r01 + a01 * r11 + a02 * r21,
            a00 * r02 + a01 * r12 + a02 * r22,
            a10 * r01 + a11 * r11 + a12 * r21,
            a10 * r02 + a11 * r12 + a12 * r22,
            a20 * r02 + a21 * r12 + a22 * r22)


_NAN = math.nan


def _urt21(c00: float, c01: float, c02: float, c11: float, c12: float, c22: float) -> list[float]:
    """Return the 6x6 upper-right triangle, row-major (ODOMETRY/VISION_* layout), of a position-only block.

    Rows/cols 3..5 (the attitude) are unknown: NaN, which PX4 reads as "use EKF2_EVA_NOISE".
    """
    n = _NAN
    return [c00, c01, c02, n, n, n, c11, c12, n, n, n, c22, n, n, n, n, n, n, n, n, n]


_HEADER = struct.Struct("<BBBBBBBHB")  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, msgid (24 bit)


def _x25(buf: bytes) -> int:
    # CRC-16/MCRF4XX is MAVLink's X.25 (pymavlink's mavcrc uses the same fastcrc function when it is installed,
    # and pymavlink requires it): ~0.5 us for ODOMETRY, against ~34 us for pymavlink's per-byte Python loop and
    # ~2.5 us for binascii's crc_hqx on bit-reversed bytes
    return _mcrf4xx(buf)


class _Frame:
    """One message type packed straight into MAVLink 2 bytes, as pymavlink's ``_pack`` does (unsigned only).

    The layout (struct, CRC extra, id) is read off pymavlink's own message class, so pymavlink stays the
    owner of the wire format; this only skips the per-message object and the Python CRC loop.
    """

    def __init__(self, cls: Any, sysid: int, compid: int) -> None:  # a pymavlink message class (untyped)
        self.body = cls.unpacker
        self.extra = bytes([cls.crc_extra])
        self.id_lo, self.id_hi = cls.id & 0xFFFF, cls.id >> 16
        self.sysid, self.compid = sysid, compid

    def pack(self, seq: int, *fields: float) -> bytes:
        payload = self.body.pack(*fields).rstrip(b"\0") or b"\0"  # MAVLink 2 trims trailing zeros, keeps one byte
        head = _HEADER.pack(253, len(payload), 0, 0, seq, self.sysid, self.compid, self.id_lo, self.id_hi)
        crc = _x25(head[1:] + payload + self.extra)
        return b"".join((head, payload, bytes((crc & 0xFF, crc >> 8))))


class VehicleLink:
    """A MAVLink 2 link to one vehicle that sends mocap estimates and heartbeats (thread-safe).

    Parameters
    ----------
    url : pymavlink connection string (``udpout:127.0.0.1:14580``, ``udpin:...``, ``tcp:...``, ``serial:...``).
    sysid : our system id: the vehicle's own (a companion component of the same system).
    message : "odometry" (default) or "vision" (VISION_POSITION_ESTIMATE).
    signing_key : 32-byte MAVLink 2 signing key of the vehicle, or None (unsigned).
    """

    def __init__(self, url: str, *, sysid: int = 1, message: str = "odometry",
                 signing_key: bytes | None = None) -> None:
        if message not in MESSAGES:
            raise InputError(f"--message: {message!r}: choose from {', '.join(MESSAGES)}")
        os.environ.setdefault("MAVLINK20", "1")  # ODOMETRY.quality is a MAVLink 2 extension
        from pymavlink import mavutil  # lazy: pymavlink (~0.3 s: its generated dialect), only when this runs

        device, rate = split_serial(url)  # CONTRACT.md's serial:DEV:BAUD; pymavlink wants the device and baud apart
        if url.startswith("serial:") and (not device or rate is None):
            raise InputError(f"--vehicle: {url!r}: need serial:DEVICE:BAUD, e.g. serial:/dev/ttyACM0:921600")
        baud = 115200 if rate is None else rate
        try:
            self._conn = mavutil.mavlink_connection(
                device, baud=baud, source_system=sysid, source_component=MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY,
                autoreconnect=True,
            )
        except Exception as exc:  # pymavlink raises bare OSError/ValueError/SerialException by URL kind
            raise InputError(f"--vehicle: cannot open {url!r}: {exc}") from None
        if signing_key is not None:  # a vehicle with signing on drops every unsigned estimate
            self._conn.setup_signing(signing_key, sign_outgoing=True, link_id=SIGNING_LINK_ID)
        self._mav = self._conn.mav
        self._lib = mavutil.mavlink
        lib = self._lib
        # unsigned links pack estimates directly; a signed one goes through pymavlink (it owns the signature)
        self._fast = signing_key is None
        self._odom = _Frame(lib.MAVLink_odometry_message, sysid, MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
        self._vision = _Frame(lib.MAVLink_vision_position_estimate_message, sysid, MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
        self.url = url
        self.message = message
        self._odometry = message == "odometry"
        self._lock = threading.Lock()
        self.sent = 0  # estimates sent

    def send(self, est: TrackEstimate) -> None:
        """Send one estimate (ODOMETRY or VISION_POSITION_ESTIMATE), converted to NED/FRD."""
        # Straight-line scalar code: this runs once per mocap sample (3,600/s for ten bodies at 360 Hz), and
        # loops, comprehensions and small helpers cost several times their hot-loop price when the caches
        # are cold between samples (bench/bench_bridge.py, "stages")
        n, e, d = zup_to_ned(*est.pos)
        q = quat_zup_to_ned(*est.quat)
        pc, vc = est.pos_cov, est.vel_cov
        (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = pc
        (b0, b1, b2), (b3, b4, b5), (b6, b7, b8) = vc
        # A track's covariances are isotropic (P (x) I3, mocap_bridge/track.py): s I is the same in every frame
        # (M s I M^T = s I for the axis permutation and for the body rotation), so the products are skipped;
        # they would only add rounding (tests/test_bridge_mavlink.py holds the two equal to 1e-12)
        isotropic = (a0 == a4 == a8 and b0 == b4 == b8
                     and a1 == a2 == a3 == a5 == a6 == a7 == b1 == b2 == b3 == b5 == b6 == b7 == 0.0)
        if isotropic:
            pcov = _urt21(a0, 0.0, 0.0, a0, 0.0, a0)
        else:
            (c00, c01, c02), (_, c11, c12), (_, _, c22) = _cov_to_ned(pc)
            pcov = _urt21(c00, c01, c02, c11, c12, c22)
        usec = max(0, int(round(est.t * 1e6)))
        reset = est.reset_counter & 0xFF
        lib = self._lib
        with self._lock:
            if self._odometry:
                vn, ve, vd = zup_to_ned(*est.vel)
                r = quat_matrix(*q)  # body FRD -> NED; its transpose takes NED into the body
                (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
                vb0 = r00 * vn + r10 * ve + r20 * vd
                vb1 = r01 * vn + r11 * ve + r21 * vd
                vb2 = r02 * vn + r12 * ve + r22 * vd
                vcov = _urt21(b0, 0.0, 0.0, b0, 0.0, b0) if isotropic else _urt21(*_rt_c_r_upper(r, _cov_to_ned(vc)))
                if self._fast:  # wire order: time, xyz, q, v, rates, covariances, frames, reset, estimator, quality
                    self._write(self._odom.pack(
                        self._mav.seq, usec, n, e, d, *q, vb0, vb1, vb2, _NAN, _NAN, _NAN,
                        *pcov, *vcov, lib.MAV_FRAME_LOCAL_NED, lib.MAV_FRAME_BODY_FRD, reset,
                        lib.MAV_ESTIMATOR_TYPE_VISION, int(est.quality)))
                else:
                    self._mav.odometry_send(
                        usec, lib.MAV_FRAME_LOCAL_NED, lib.MAV_FRAME_BODY_FRD,
                        n, e, d, list(q), vb0, vb1, vb2,
                        _NAN, _NAN, _NAN,  # angular rates: mocap has none
                        pcov, vcov, reset, lib.MAV_ESTIMATOR_TYPE_VISION, int(est.quality),
                    )
            else:
                roll, pitch, yaw = euler_zyx(*q)
                if self._fast:
                    self._write(self._vision.pack(self._mav.seq, usec, n, e, d, roll, pitch, yaw, *pcov, reset))
                else:
                    self._mav.vision_position_estimate_send(usec, n, e, d, roll, pitch, yaw, pcov, reset)
            self.sent += 1

    def _write(self, buf: bytes) -> None:
        # what pymavlink's MAVLink.send does after packing: write, then advance the shared sequence number
        mav = self._mav
        mav.file.write(buf)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)

    def heartbeat(self) -> None:
        """Send one HEARTBEAT as an onboard controller (type 18), autopilot INVALID."""
        lib = self._lib
        with self._lock:
            self._mav.heartbeat_send(lib.MAV_TYPE_ONBOARD_CONTROLLER, lib.MAV_AUTOPILOT_INVALID, 0, 0,
                                     lib.MAV_STATE_ACTIVE)

    def close(self) -> None:
        """Close the link (idempotent)."""
        with self._lock, contextlib.suppress(OSError):
            self._conn.close()
