"""One UDP MAVLink 2 endpoint of the emulated vehicle, as PX4 SITL opens them, with injected latency and loss.

PX4 SITL instance N opens an API link (local port 14580+N, sending to
14540+N) and a GCS link (local 18570+N, sending to 14550): ``wire.ports``. The vehicle
speaks first, to the configured target, so a client listening with
``udpin`` finds it; every address that sends a valid message of a known id (and, with signing,
correctly signed and fresh) becomes a peer that gets everything the link sends
for as long as it keeps talking, so the host, the mocap bridge and a ground
station can share one port as they do with PX4.

Every datagram is parsed on its own: a truncated frame cannot swallow the
next sender's message. Nothing here blocks: ``receive`` takes at most a
bounded number of datagrams per call, so a flood costs the control loop a
bounded time per cycle and the kernel drops the excess.

Fault injection (``LinkFaults``) is applied per datagram, in each direction
independently: ``loss`` drops it with that probability, ``latency_s`` holds it
back by that much *vehicle* time (at ``--speed S`` the wall-clock delay is
latency / S, so a sped-up session sees the same latency relative to its own
clock).
"""

from __future__ import annotations

import errno
import os
import random
import socket
from collections import deque
from dataclasses import dataclass
from typing import Any, Iterator

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4.signing import SigningStreams, VehicleMAVLink, enable_signing  # noqa: E402
from trajectories.errors import InputError  # noqa: E402

MAX_PEERS = 8  # addresses fanned out to; more would let a spoofing flood multiply our output
PEER_TIMEOUT_S = 10.0  # wall s of silence after which a learned peer is forgotten
_MAX_DATAGRAM = 2048  # bytes; a MAVLink 2 frame is at most 280

# one valid message and its sender (host, port); pymavlink's message classes are untyped (Any)
Received = tuple[mavlink2.MAVLink_message, tuple[str, int]]


@dataclass(frozen=True)
class LinkFaults:
    """Faults injected on a link, each direction independently."""

    latency_s: float = 0.0  # s of vehicle time added to every datagram, one way
    loss: float = 0.0  # probability in [0, 1) that a datagram is dropped

    def __post_init__(self) -> None:
        if not (0.0 <= self.latency_s < 10.0):
            raise InputError(f"--latency-ms: must be in [0, 10000), got {self.latency_s * 1000.0:g}")
        if not (0.0 <= self.loss < 1.0):
            raise InputError(f"--loss: must be a fraction in [0, 1), got {self.loss:g}")


@dataclass
class LinkCounters:
    """What a link has seen (for the stop summary and tests)."""

    datagrams_in: int = 0
    messages_in: int = 0
    bad_frames: int = 0  # bad CRC, truncated, garbage, unknown message
    bad_signatures: int = 0  # unsigned, forged or replayed with signing on
    dropped_in: int = 0  # injected loss
    dropped_out: int = 0  # injected loss
    datagrams_out: int = 0


def _bound(name: str, local_port: int) -> socket.socket:
    """Return a non-blocking UDP socket bound to 127.0.0.1:``local_port``; InputError when it is taken."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", local_port))
    except OSError as exc:
        sock.close()
        raise InputError(f"--instance: {name} port udp:127.0.0.1:{local_port} is busy ({exc.strerror}); "
                         "is another emulator running with this instance?") from None
    sock.setblocking(False)
    return sock


class MavlinkLink:
    """A non-blocking UDP MAVLink 2 endpoint bound to ``local_port`` that speaks first to ``target``."""

    def __init__(
        self,
        name: str,
        local_port: int,
        target: tuple[str, int],
        sysid: int,
        compid: int,
        faults: LinkFaults = LinkFaults(),
        signing_key: bytes | None = None,
        link_id: int = 0,
        seed: int = 0,
        signing_streams: SigningStreams | None = None,
        sock: Any = None,
    ) -> None:
        """``sock``: a datagram endpoint to use instead of a UDP socket bound to ``local_port`` (its ``sendto``,
        ``recvfrom``, ``fileno``, ``close``): the in-memory link of the in-process tests."""
        self.name = name
        self.target = target
        self.faults = faults
        self.counters = LinkCounters()
        self._rng = random.Random(seed)
        self._sock = sock if sock is not None else _bound(name, local_port)
        self.mav = VehicleMAVLink(self, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        if signing_key is not None:
            enable_signing(self.mav, signing_key, link_id, signing_streams)
        self._peers: dict[tuple[str, int], float] = {}  # address -> wall time last heard
        self._wall = 0.0
        self._vt = 0.0  # vehicle time of the current cycle (for latency)
        self._out: deque[tuple[float, bytes, tuple[str, int] | None]] = deque()
        self.reply_to: tuple[str, int] | None = None  # set by the vehicle while it answers one sender
        self._in: deque[tuple[float, bytes, tuple[str, int]]] = deque()
        self.refused_from: tuple[str, int] | None = None  # sender of the last frame refused for its signature

    # --- the socket -------------------------------------------------------------------------
    def fileno(self) -> int:
        """Return the socket's file descriptor (for select)."""
        return self._sock.fileno()

    def close(self) -> None:
        """Close the socket; pending delayed datagrams are discarded."""
        self._sock.close()

    def set_clock(self, vehicle_t: float, wall_t: float) -> None:
        """Tell the link the current vehicle time and wall time (s), used for latency and peer expiry."""
        self._vt = vehicle_t
        self._wall = wall_t

    # --- sending ----------------------------------------------------------------------------
    def write(self, buf: bytes) -> None:
        """Send one packed frame (pymavlink calls this from ``mav.*_send``), after latency and loss.

        While ``reply_to`` is set (the vehicle is answering one sender) the frame goes to that
        address only, so one client's requests are not multiplied to every peer.
        """
        if self.faults.latency_s > 0.0:
            self._out.append((self._vt + self.faults.latency_s, bytes(buf), self.reply_to))
        else:
            self._emit(buf, self.reply_to)

    def flush(self) -> None:
        """Send the delayed frames whose time has come."""
        out = self._out
        while out and out[0][0] <= self._vt:
            _, buf, addr = out.popleft()
            self._emit(buf, addr)

    def _emit(self, buf: bytes, only: tuple[str, int] | None = None) -> None:
        for addr in ((only,) if only is not None else self._destinations()):
            if self.faults.loss > 0.0 and self._rng.random() < self.faults.loss:
                self.counters.dropped_out += 1
                continue
            try:
                self._sock.sendto(buf, addr)
                self.counters.datagrams_out += 1
            except OSError as exc:
                # a full socket buffer or an ICMP "port unreachable" must never stop the vehicle
                if exc.errno not in (errno.EAGAIN, errno.ECONNREFUSED, errno.ENOBUFS, errno.EWOULDBLOCK):
                    raise

    def _destinations(self) -> Iterator[tuple[str, int]]:
        yield self.target
        stale = [a for a, t in self._peers.items() if self._wall - t > PEER_TIMEOUT_S]
        for a in stale:
            del self._peers[a]
        for addr in self._peers:
            if addr != self.target:
                yield addr

    # --- receiving --------------------------------------------------------------------------
    def receive(self, max_datagrams: int) -> list[Received]:
        """Return (message, sender address) for the valid messages that arrived and whose latency passed; never
        blocks."""
        for _ in range(max_datagrams):
            try:
                data, addr = self._sock.recvfrom(_MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break  # e.g. ECONNREFUSED reported for an earlier send: nothing to read
            self.counters.datagrams_in += 1
            if self.faults.loss > 0.0 and self._rng.random() < self.faults.loss:
                self.counters.dropped_in += 1
                continue
            if self.faults.latency_s > 0.0:
                self._in.append((self._vt + self.faults.latency_s, data, addr))
            else:
                self._in.append((self._vt, data, addr))
        messages: list[Received] = []
        pending = self._in
        while pending and pending[0][0] <= self._vt:
            _, data, addr = pending.popleft()
            messages.extend((m, addr) for m in self._parse(data, addr))
        return messages

    def _parse(self, data: bytes, addr: tuple[str, int]) -> list[mavlink2.MAVLink_message]:
        mav = self.mav
        try:
            parsed = mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises more than MAVError on hostile input (struct, index errors)
            parsed = []
            self.counters.bad_frames += 1
        # one datagram, one parse: drop any partial frame so it cannot eat the next datagram
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        good = []
        for msg in parsed:
            kind = msg.get_type()
            if kind == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")):
                    self.counters.bad_signatures += 1
                    self.refused_from = addr
                else:
                    self.counters.bad_frames += 1
                continue
            if kind.startswith("UNKNOWN_"):  # an id we cannot read: no message, and no peer made from it
                self.counters.bad_frames += 1
                continue
            good.append(msg)
        if good:
            self.counters.messages_in += len(good)
            if addr in self._peers or len(self._peers) < MAX_PEERS:
                self._peers[addr] = self._wall
        return good
