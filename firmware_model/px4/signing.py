"""MAVLink 2 message signing for the emulated vehicle: the key file, and a parser that rejects replays.

Key file (``--signing-key FILE``): either exactly 32 raw bytes, or 64
hexadecimal characters (surrounding whitespace and a trailing newline are
allowed), the format ``mavproxy``'s ``signing setup`` and most lab scripts
write. With a key, every message the vehicle sends is signed and every
message it receives must carry a valid signature whose 48-bit timestamp is
newer than the last one seen on that (link id, system, component) stream
(MAVLink signing spec, https://mavlink.io/en/guide/message_signing.html).

Two rules of the spec pymavlink does not keep, kept here:

- The streams' timestamps belong to the *vehicle*, not to one socket: all of
  its links share one `SigningStreams`, so a signed frame captured on the API
  port and replayed to the GCS port is as stale there as on its own port.
- With signing on, an unsigned frame is refused whatever its message id
  (pymavlink returns frames of ids it does not know before it looks at the
  signature); a frame of an unknown id must be signed like any other.
"""

from __future__ import annotations

import hashlib
import os
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from trajectories.errors import InputError  # noqa: E402
from trajectories.files import read_input_file  # noqa: E402

KEY_BYTES = 32
_EPOCH_2015 = 1420070400  # s, 2015-01-01T00:00:00Z: the signing timestamp's epoch (MAVLink spec)
_NEW_STREAM_WINDOW = 6000 * 1000  # 10 us units = 60 s: how far a new stream may lag (as pymavlink)


def load_signing_key(path: str) -> bytes:
    """Return the 32-byte secret key stored in ``path`` (raw bytes or 64 hex characters)."""
    data = read_input_file(path, "signing key", 4096)
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise InputError(f"{path}: signing key must be {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hex characters, found "
                     f"{len(data)} bytes")


def signing_timestamp_now() -> int:
    """Return the current MAVLink signing timestamp (units of 10 us since 2015-01-01 UTC)."""
    return int((time.time() - _EPOCH_2015) * 100_000)


class SigningStreams:
    """The last accepted timestamp per (link id, system, component) stream, shared by all of a vehicle's links."""

    def __init__(self) -> None:
        self.timestamps: dict[tuple[int, int, int], int] = {}
        self.newest = 0  # 10 us units: the newest timestamp accepted on any stream


class VehicleMAVLink(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 codec with a replay check that a forged message cannot poison.

    pymavlink records a stream's timestamp before it verifies the signature,
    so one forged packet with a far-future timestamp would lock the real
    sender out; here the timestamp is recorded only once the signature holds,
    in the vehicle's shared `SigningStreams` (``streams``, set by `enable_signing`).
    """

    streams: SigningStreams | None = None

    def decode(self, msgbuf: bytearray) -> mavlink2.MAVLink_message:
        """Return the message in one frame; with signing on, refuse it unless it is validly signed (any id)."""
        if self.signing.secret_key is None:
            return super().decode(msgbuf)
        signed = (len(msgbuf) > 2 and msgbuf[0] == mavlink2.PROTOCOL_MARKER_V2
                  and msgbuf[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
        if not signed:
            raise mavlink2.MAVError("unsigned message refused: signature required (signing is on)")
        msg_id = msgbuf[7] | (msgbuf[8] << 8) | (msgbuf[9] << 16) if len(msgbuf) > 9 else -1
        if msg_id not in mavlink2.mavlink_map:
            # pymavlink would return it as MAVLink_unknown without checking: check it here
            if not self.check_signature(msgbuf, msgbuf[5], msgbuf[6]):
                raise mavlink2.MAVError(f"bad signature on message id {msg_id}")
        return super().decode(msgbuf)

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:  # noqa: N803 (pymavlink's names)
        """Return True if ``msgbuf``'s signature is valid and its timestamp newer than its stream's last."""
        signing = self.signing
        if signing.secret_key is None:
            return False
        h = hashlib.sha256()
        h.update(signing.secret_key)
        h.update(msgbuf[:-6])
        if h.digest()[:6] != bytes(msgbuf[-6:]):
            return False
        tlow, thigh = self.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = tlow + (thigh << 32)
        streams = self.streams if self.streams is not None else _own_streams(self)
        stream_key = (msgbuf[-13], srcSystem, srcComponent)
        last = streams.timestamps.get(stream_key)
        if last is not None:
            if timestamp <= last:
                return False  # replay (on this link or another of the vehicle's), or a reordered older packet
        elif timestamp + _NEW_STREAM_WINDOW < max(signing.timestamp, streams.newest):
            return False  # a "new" stream far in the past: a recorded session replayed
        streams.timestamps[stream_key] = timestamp
        streams.newest = max(streams.newest, timestamp)
        signing.timestamp = max(signing.timestamp, timestamp)
        return True


def _own_streams(mav: "VehicleMAVLink") -> SigningStreams:
    mav.streams = SigningStreams()
    return mav.streams


def enable_signing(mav: mavlink2.MAVLink, key: bytes, link_id: int, streams: SigningStreams | None = None) -> None:
    """Make ``mav`` sign everything it sends and accept only correctly signed messages.

    ``streams``: the vehicle's shared `SigningStreams` (one per vehicle, passed to every link).
    """
    if isinstance(mav, VehicleMAVLink):
        mav.streams = streams if streams is not None else SigningStreams()
    mav.signing.secret_key = key
    mav.signing.link_id = link_id
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = signing_timestamp_now()
    mav.signing.allow_unsigned_callback = None  # unsigned messages are rejected, all of them
