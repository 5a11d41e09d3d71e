"""The pose stream contract (docs/CONTRACT.md, "Pose stream"): what a camera or pose estimator publishes on zenoh.

    pose/<subject>/<keypoint>   one PoseSample per camera frame (JSON)
    pose/<subject>/info         PoseInfo: fps, units and calibration, clock, source; at start, 1 Hz, and at the end

A sample's position is in the camera plane: metres (``units = "m"``: x right,
y up) or pixels (``units = "px"``: x right, y down, converted with the info's
``m_per_px``). ``t`` is the capture time on the source's clock; the info's
``clock`` says whether the host can compare it with its own (``monotonic``:
CLOCK_MONOTONIC of the same machine, ``realtime``: Unix time of an NTP-synced
machine) or not (``local``: then the info's declared ``latency_s`` is used).

JSON because any estimator (DeepLabCut-Live, MediaPipe, OpenPose, a marker
tracker) can write it in one line of any language; a sample is ~100 bytes.
"""

from __future__ import annotations

import enum
import json
import math
import re
from dataclasses import asdict, dataclass
from typing import Any, Mapping

from firmware_model.wire.zenoh_session import Endpoints, open_session
from trajectories.errors import InputError, parse_choice

KEY_PREFIX = "pose"
INFO_KEYPOINT = "info"
_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")  # one zenoh key chunk: no '/', '*', '$', '?', '#'
POSE_BASE = 17300  # tcp: `hil pose` listens on 17300 + N without --zenoh-config (17300-17339; fly's fabric is 17500+)


class Units(enum.StrEnum):
    """What a sample's x, y are."""

    METRES = "m"  # camera plane, x right, y up
    PIXELS = "px"  # image, x right, y down; metres through PoseInfo.m_per_px


class SourceClock(enum.StrEnum):
    """Which clock a sample's capture time ``t`` is on."""

    MONOTONIC = "monotonic"  # CLOCK_MONOTONIC of the host `hil live` runs on (a source on the same machine)
    REALTIME = "realtime"  # Unix time (s); comparable when both machines are NTP-synced
    LOCAL = "local"  # the source's own: the latency is the info's declared latency_s


class StreamState(enum.StrEnum):
    """PoseInfo.state: an ``end`` record ends a live session cleanly (a source gone silent is a lost pose)."""

    STREAMING = "streaming"
    END = "end"


@dataclass(frozen=True)
class PoseSample:
    """One keypoint in one camera frame."""

    t: float  # s, capture time on the source's clock (PoseInfo.clock)
    frame: int  # the camera's frame index (gaps are dropped frames)
    x: float  # m (right) or px (right), per PoseInfo.units
    y: float  # m (up) or px (down)
    confidence: float  # 0..1, the estimator's own

    def encode(self) -> bytes:
        """Return the JSON payload."""
        return json.dumps(asdict(self), separators=(",", ":")).encode()


@dataclass(frozen=True)
class PoseInfo:
    """The stream's description, on ``pose/<subject>/info``."""

    fps: float  # frames per second of the camera
    source: str  # free text: "hil pose replay S2-T4", "DeepLabCut-Live", ...
    units: Units = Units.METRES
    m_per_px: float | None = None  # m per pixel in the camera plane (units "px" only)
    clock: SourceClock = SourceClock.MONOTONIC
    latency_s: float | None = None  # s, declared capture-to-publish latency (used with clock "local")
    state: StreamState = StreamState.STREAMING

    def __post_init__(self) -> None:
        object.__setattr__(self, "units", parse_choice(Units, self.units, "pose info: units"))
        object.__setattr__(self, "clock", parse_choice(SourceClock, self.clock, "pose info: clock"))
        object.__setattr__(self, "state", parse_choice(StreamState, self.state, "pose info: state"))
        if not (math.isfinite(self.fps) and 0.5 <= self.fps <= 1000.0):
            raise InputError(f"pose info: fps {self.fps!r}: must be within 0.5..1000")
        if self.units is Units.PIXELS and not (self.m_per_px is not None and 0.0 < self.m_per_px < 1.0):
            raise InputError("pose info: units \"px\" needs m_per_px within (0, 1)")
        if self.latency_s is not None and not (math.isfinite(self.latency_s) and 0.0 <= self.latency_s <= 5.0):
            raise InputError(f"pose info: latency_s {self.latency_s!r}: must be within 0..5 s")

    def encode(self) -> bytes:
        """Return the JSON payload."""
        return json.dumps({k: (str(v) if isinstance(v, enum.Enum) else v) for k, v in asdict(self).items()},
                          separators=(",", ":")).encode()

    def metres(self, sample: PoseSample) -> tuple[float, float]:
        """Return the sample's camera-plane position (m): x right, z up."""
        if self.units is Units.PIXELS:
            assert self.m_per_px is not None  # __post_init__ refuses units "px" without m_per_px
            k = float(self.m_per_px)
            return sample.x * k, -sample.y * k
        return sample.x, sample.y


def sample_key(subject: str, keypoint: str) -> str:
    """Return ``pose/<subject>/<keypoint>``; InputError naming a part that is not one key chunk."""
    for what, name in (("subject", subject), ("keypoint", keypoint)):
        if not _NAME.match(name):
            raise InputError(f"pose {what} {name!r}: letters, digits, '_' and '-' only")
    if keypoint == INFO_KEYPOINT:
        raise InputError(f"pose keypoint {keypoint!r}: reserved for the stream's info record")
    return f"{KEY_PREFIX}/{subject}/{keypoint}"


def parse_key(key: str, where: str = "--pose") -> tuple[str, str]:
    """Return (subject, keypoint) of ``pose/<subject>/<keypoint>``; InputError naming ``where`` otherwise."""
    parts = key.split("/")
    if len(parts) != 3 or parts[0] != KEY_PREFIX:
        raise InputError(f"{where} {key!r}: must be pose/<subject>/<keypoint> (e.g. pose/infant1/ankle_left)")
    sample_key(parts[1], parts[2])
    return parts[1], parts[2]


def info_key(subject: str) -> str:
    """Return ``pose/<subject>/info``."""
    return f"{KEY_PREFIX}/{subject}/{INFO_KEYPOINT}"


def _json(payload: bytes, what: str) -> Mapping[str, Any]:
    try:
        doc = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"{what}: not JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise InputError(f"{what}: must be a JSON object")
    return doc


def decode_sample(payload: bytes, key: str) -> PoseSample:
    """Return the PoseSample of a payload; InputError naming the key and field when malformed."""
    doc = _json(payload, key)
    unknown = set(doc) - {"t", "frame", "x", "y", "confidence"}
    if unknown:
        raise InputError(f"{key}: unknown field {sorted(unknown)[0]!r}")
    vals = {}
    for name in ("t", "x", "y", "confidence"):
        v = doc.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"{key}: {name}: must be a finite number, got {v!r}")
        vals[name] = float(v)
    frame = doc.get("frame")
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise InputError(f"{key}: frame: must be an integer >= 0, got {frame!r}")
    if not 0.0 <= vals["confidence"] <= 1.0:
        raise InputError(f"{key}: confidence: must be within 0..1, got {vals['confidence']!r}")
    return PoseSample(t=vals["t"], frame=frame, x=vals["x"], y=vals["y"], confidence=vals["confidence"])


def decode_info(payload: bytes, key: str) -> PoseInfo:
    """Return the PoseInfo of a payload; InputError naming the key and field when malformed."""
    doc = _json(payload, key)
    fields = set(PoseInfo.__dataclass_fields__)
    unknown = set(doc) - fields
    if unknown:
        raise InputError(f"{key}: unknown field {sorted(unknown)[0]!r}")
    if "fps" not in doc or "source" not in doc:
        raise InputError(f"{key}: fps and source are required")
    try:
        return PoseInfo(**doc)
    except InputError as exc:
        raise InputError(f"{key}: {exc}") from None
    except TypeError as exc:
        raise InputError(f"{key}: {exc}") from None


def default_endpoints(role: str, instance: int) -> Endpoints:
    """Return the loopback endpoints of a pose ``source`` or ``live`` consumer of instance N (no --zenoh-config)."""
    port = f"tcp/127.0.0.1:{POSE_BASE + instance}"
    if role == "source":
        return {"listen": [port], "connect": []}
    if role == "live":
        return {"listen": ["tcp/127.0.0.1:0"], "connect": [port]}
    raise ValueError(f"role {role!r}: source or live")


def open_pose_session(role: str, instance: int, zenoh_config: str | None):
    """Return a zenoh session of ``role`` on ``zenoh_config`` or, without one, on instance N's loopback port."""

    if zenoh_config is not None:
        return open_session(zenoh_config)
    try:
        return open_session(None, **default_endpoints(role, instance))
    except InputError as exc:  # zenoh_session names --zenoh-config, which this user did not give
        why = str(exc).removeprefix("--zenoh-config: ")
        raise InputError(f"--instance {instance}: the pose stream's loopback port {POSE_BASE + instance}: {why} "
                         "(another `hil pose` on this instance?)") from None
