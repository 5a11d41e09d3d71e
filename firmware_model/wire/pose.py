"""The pose codec of the mocap fabric: raw ``mocap/<body>/pose`` both ways, ``kickflight/<vehicle>/state`` out.

Layouts are docs/CONTRACT.md's. A raw pose is UTF-8 JSON
``{"t": s, "pos": [x, y, z], "quat": [w, x, y, z]}`` in the lab frame (z up,
metres) on ``mocap/<body>/pose``, or the same eight numbers in 72 bytes of
binary (``PoseFormat.BINARY``: version byte 1, 7 zero bytes, then t, x, y, z,
qw, qx, qy, qz as little-endian float64) on ``mocap/<body>/pose/bin``: the
key suffix says which, so a subscriber never guesses. A mocap frame of several
bodies may go as one payload on ``mocap/frame/bin`` (``PoseFormat.FRAME``: an
8-byte header, version byte 2 and the body count as little-endian uint16 at
byte 2, then per body its name, UTF-8 NUL-padded to 16 bytes, and its 72-byte
binary pose): one zenoh sample per frame instead of one per body. Binary is for rates
where JSON's parse shows (ten bodies at 360 Hz: ~5 us hot, ~50 us cold per
sample against ~1 us). Writers (the virtual mocap, the bridge's real sources) and the reader
(the bridge) share this one module, so they cannot drift apart; the parser refuses anything
else with ``MalformedPose`` (a payload on the wire is not a user error, so it
is counted and dropped, never raised to the CLI).
"""

from __future__ import annotations

import enum
import json
import math
import struct
from dataclasses import dataclass
from typing import Sequence

__all__ = ["PoseSample", "PoseFormat", "MalformedPose", "pose_key", "parse_pose", "parse_pose_binary", "encode_pose",
           "encode_pose_binary", "encode_frame_binary", "split_frame", "frame_name", "encode_state"]

BINARY_VERSION = 1  # first byte of a binary pose; any other value is refused (a later layout gets a new number)
_BINARY = struct.Struct("<B7x8d")  # version, padding (the floats 8-byte aligned), t, x, y, z, qw, qx, qy, qz
FRAME_VERSION = 2  # first byte of a frame of binary poses
FRAME_KEY = "mocap/frame/bin"
FRAME_NAME_BYTES = 16  # a body name in a frame: UTF-8, NUL-padded to this length (longer names: per-body keys)
_FRAME_HEAD = struct.Struct("<BxH4x")  # version, reserved, body count, padding (the records 8-byte aligned)
_RECORD = FRAME_NAME_BYTES + _BINARY.size


class PoseFormat(str, enum.Enum):
    """How a raw pose is written on the wire; the key suffix names it (``pose_key``)."""

    JSON = "json"  # mocap/<body>/pose: UTF-8 JSON, the default and what every tool can read
    BINARY = "binary"  # mocap/<body>/pose/bin: 72 bytes, see the module docstring
    FRAME = "frame"  # mocap/frame/bin: the binary poses of several bodies in one payload


def pose_key(body: str, fmt: PoseFormat = PoseFormat.JSON) -> str:
    """Return the zenoh key the raw poses of ``body`` in format ``fmt`` are put on (frames: one key for all)."""
    if fmt is PoseFormat.FRAME:
        return FRAME_KEY
    return f"mocap/{body}/pose/bin" if fmt is PoseFormat.BINARY else f"mocap/{body}/pose"


class MalformedPose(ValueError):
    """A payload that is not a CONTRACT.md pose; the message says what is wrong."""


@dataclass(frozen=True)
class PoseSample:
    """One rigid-body sample from the mocap system.

    t : sample time (s; the mocap's clock: sim time for the virtual mocap, host time for real systems).
    pos : (x, y, z) lab frame, z up (m).
    quat : (w, x, y, z) body (FLU) to lab attitude, unit norm.
    """

    t: float
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]


def _finite_list(doc: dict, key: str, n: int) -> tuple[float, ...]:
    value = doc.get(key)
    if not isinstance(value, list) or len(value) != n:
        raise MalformedPose(f"{key!r}: need a list of {n} numbers")
    out = []
    for v in value:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MalformedPose(f"{key!r}: need a list of {n} numbers")
        f = float(v)
        if not math.isfinite(f):
            raise MalformedPose(f"{key!r}: non-finite value")
        out.append(f)
    return tuple(out)


def parse_pose(payload: bytes) -> PoseSample:
    """Return the ``PoseSample`` in a raw pose payload.

    Raises
    ------
    MalformedPose : not UTF-8 JSON, missing or extra-typed fields, non-finite
        numbers (JSON ``NaN`` included), or a quaternion far from unit norm.
    """
    try:
        doc = json.loads(payload.decode("utf-8"))  # json.loads(bytes) would also accept UTF-16/32
    except (ValueError, UnicodeDecodeError) as exc:
        raise MalformedPose(f"not JSON: {str(exc)[:60]}") from None
    if type(doc) is dict:
        # fast path for what every publisher sends (floats only): the bridge parses 3,600 poses/s for ten
        # bodies at 360 Hz, and the general checks below cost twice as much; anything else takes them
        t, pos, quat = doc.get("t"), doc.get("pos"), doc.get("quat")
        if type(t) is float and type(pos) is list and type(quat) is list and len(pos) == 3 and len(quat) == 4:
            x, y, z = pos
            w, a, b, c = quat
            if (type(x) is float and type(y) is float and type(z) is float and type(w) is float
                    and type(a) is float and type(b) is float and type(c) is float
                    and math.isfinite(t + x + y + z + w + a + b + c)):  # a NaN or inf makes the sum non-finite
                norm = _norm4(w, a, b, c)
                if 0.9 < norm < 1.1:
                    return PoseSample(t, (x, y, z), (w / norm, a / norm, b / norm, c / norm))
    if not isinstance(doc, dict):
        raise MalformedPose("not a JSON object")
    t = doc.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(float(t)):
        raise MalformedPose("'t': need a finite number")
    pos = _finite_list(doc, "pos", 3)
    quat = _finite_list(doc, "quat", 4)
    norm = _norm4(*quat)
    if not 0.9 < norm < 1.1:
        # mocap systems send unit quaternions; anything else is a broken frame, not a rounding error
        raise MalformedPose(f"'quat': norm {norm:.3g} is not 1")
    quat = tuple(q / norm for q in quat)
    return PoseSample(float(t), pos, quat)  # type: ignore[arg-type]


def _norm4(w: float, x: float, y: float, z: float) -> float:
    # one expression for both paths, so they normalise alike (sum() of floats is compensated from Python 3.12)
    return math.sqrt(w * w + x * x + y * y + z * z)


def encode_pose(t: float, pos: Sequence[float], quat: Sequence[float]) -> bytes:
    """Return the CONTRACT.md ``mocap/<body>/pose`` payload (UTF-8 JSON bytes)."""
    return json.dumps(
        {"t": float(t), "pos": [float(pos[0]), float(pos[1]), float(pos[2])],
         "quat": [float(quat[0]), float(quat[1]), float(quat[2]), float(quat[3])]},
        separators=(",", ":"),
    ).encode()


def encode_pose_binary(t: float, pos: Sequence[float], quat: Sequence[float]) -> bytes:
    """Return the binary ``mocap/<body>/pose/bin`` payload (72 bytes)."""
    return _BINARY.pack(BINARY_VERSION, t, pos[0], pos[1], pos[2], quat[0], quat[1], quat[2], quat[3])


def parse_pose_binary(payload: bytes) -> PoseSample:
    """Return the ``PoseSample`` in a binary pose payload.

    Raises
    ------
    MalformedPose : not 72 bytes, an unknown version byte, a non-finite number, or a quaternion
        far from unit norm (the JSON parser's checks, same messages where they apply).
    """
    if len(payload) != _BINARY.size:
        raise MalformedPose(f"binary pose: {len(payload)} bytes, need {_BINARY.size}")
    version, t, x, y, z, w, a, b, c = _BINARY.unpack(payload)
    if version != BINARY_VERSION:
        raise MalformedPose(f"binary pose: version {version}, need {BINARY_VERSION}")
    if not math.isfinite(t + x + y + z + w + a + b + c):  # a NaN or inf makes the sum non-finite
        if not math.isfinite(t):
            raise MalformedPose("'t': need a finite number")
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise MalformedPose("'pos': non-finite value")
        if not (math.isfinite(w) and math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            raise MalformedPose("'quat': non-finite value")
    norm = _norm4(w, a, b, c)
    if not 0.9 < norm < 1.1:
        raise MalformedPose(f"'quat': norm {norm:.3g} is not 1")
    return PoseSample(t, (x, y, z), (w / norm, a / norm, b / norm, c / norm))


def frame_name(body: str) -> bytes:
    """Return ``body`` as a frame record names it (16 bytes, NUL-padded); ValueError if it does not fit."""
    raw = body.encode("utf-8")
    if not 0 < len(raw) <= FRAME_NAME_BYTES or b"\0" in raw:
        raise ValueError(f"body {body!r}: a frame names bodies in 1..{FRAME_NAME_BYTES} UTF-8 bytes without NUL")
    return raw.ljust(FRAME_NAME_BYTES, b"\0")


def encode_frame_binary(poses: Sequence[tuple[str, float, Sequence[float], Sequence[float]]]) -> bytes:
    """Return the ``mocap/frame/bin`` payload of (body, t, pos, quat) per body."""
    parts = [_FRAME_HEAD.pack(FRAME_VERSION, len(poses))]
    for body, t, pos, quat in poses:
        parts += [frame_name(body), encode_pose_binary(t, pos, quat)]
    return b"".join(parts)


def split_frame(payload: bytes) -> list[tuple[bytes, bytes]]:
    """Return (16-byte name, 72-byte binary pose) per body of a ``mocap/frame/bin`` payload, not yet parsed.

    Each pose goes through ``parse_pose_binary`` on its own, so one bad body costs only its sample.

    Raises
    ------
    MalformedPose : shorter than its header, an unknown version, or a length that is not the header's count
        of records.
    """
    if len(payload) < _FRAME_HEAD.size:
        raise MalformedPose(f"pose frame: {len(payload)} bytes, shorter than its {_FRAME_HEAD.size}-byte header")
    version, count = _FRAME_HEAD.unpack_from(payload)
    if version != FRAME_VERSION:
        raise MalformedPose(f"pose frame: version {version}, need {FRAME_VERSION}")
    if len(payload) != _FRAME_HEAD.size + count * _RECORD:
        raise MalformedPose(f"pose frame: {len(payload)} bytes for {count} bodies, need "
                            f"{_FRAME_HEAD.size + count * _RECORD}")
    n, r, off = FRAME_NAME_BYTES, _RECORD, _FRAME_HEAD.size
    return [(payload[i:i + n], payload[i + n:i + r]) for i in range(off, off + count * r, r)]


def encode_state(doc: dict) -> bytes:
    """Return a ``kickflight/<vehicle>/state`` payload (compact UTF-8 JSON) for a state mapping."""
    return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
