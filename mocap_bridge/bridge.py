"""The bridge: zenoh ``mocap/<body>/pose`` -> Kalman track -> MAVLink to the vehicle + zenoh state.

Each body is subscribed twice: ``mocap/<body>/pose`` (JSON) and ``mocap/<body>/pose/bin`` (the 72-byte
binary pose, ``firmware_model.wire.pose``); each subscriber's callback knows its parser, so nothing is
sniffed per sample and a publisher may use either. One more subscriber takes ``mocap/frame/bin``, the
binary poses of several bodies in one payload: its callback hands each of our bodies' poses to the same
per-body path and skips the bodies of other bridges (one zenoh sample per mocap frame instead of one per
body: zenoh's receive path, ~30 us a sample, is then paid once for all of them).

One ``Bridge`` serves any number of bodies, each with its own ``Route``
(vehicle link, system id, state key). Samples are processed on zenoh's
receiving thread by default (``dispatch="callback"``, zenoh-python's
``Callback(indirect=False)``, not a Python thread per subscriber): parse, gate, update,
send the datagram, then publish the state, with no queue between put and
datagram; ``dispatch="thread"`` hands payloads to one worker thread through a
queue instead (bench/bench_bridge.py measures both: the callback path is the
faster one, so it is the default). Nothing busy-waits: a watchdog thread
sleeps on an Event, wakes every ``tick_s`` to coast tracks whose samples
stopped, mark them lost, and send the 1 Hz heartbeats.

Time: the tracks run on the samples' own clock. Between samples the bridge
converts wall time to sample time with ``speed`` (the emulator's ``--speed``;
1 for real mocap), so a sped-up emulator coasts and loses tracks after the
same simulated gap.

Threads and zenoh objects: zenoh's Python objects are Rust objects under
pyo3's borrow checker, and ``undeclare`` borrows its object mutably for as
long as it waits (GIL released), so a ``put`` from another thread meanwhile
fails with "RuntimeError: Already mutably borrowed". Hence every use of a
body's state publisher and vehicle link (callback, worker, watchdog: put,
heartbeat; ``stop``: undeclare, close) happens under that body's lock, and
each of them checks ``_stop`` under the lock first, so nothing touches an
object that ``stop`` is undeclaring or has undeclared, even when a thread
outlives its join timeout.

``kickflight/<vehicle>/state`` payload (UTF-8 JSON): ``t`` (s, sample
clock), ``pos`` [x, y, z] (m), ``vel`` [vx, vy, vz] (m/s), lab frame z up;
``pos_cov``/``vel_cov`` 3x3 lists; ``age`` (s since the latest accepted
sample), ``status`` (acquiring | tracking | coasting | lost), ``quality``
(0..100), ``reset_counter``, ``body``, ``wall`` (sender's time.time()).
Consumers that fly or record on it should use ``status`` tracking or coasting.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

import zenoh

from firmware_model.wire.pose import (
    FRAME_KEY,
    MalformedPose,
    PoseFormat,
    PoseSample,
    encode_state,
    frame_name,
    parse_pose,
    parse_pose_binary,
    pose_key,
    split_frame,
)
from mocap_bridge.track import FilterConfig, Track, TrackEstimate, TrackStatus
from mocap_bridge.vehicle_link import VehicleLink
from trajectories.errors import InputError

DISPATCH = ("callback", "thread")
_SENT_STATUSES = (TrackStatus.TRACKING, TrackStatus.COASTING)
_WARN_EVERY_S = 2.0  # at most one warning of each kind per body this often
_STATUS_TEXT = {s: s.value for s in TrackStatus}
_STATUS_JSON = {s: json.dumps(s.value) for s in TrackStatus}
_STATE_FMT = ('{"t":%s,"pos":[%s,%s,%s],"vel":[%s,%s,%s],"pos_cov":[[%s,%s,%s],[%s,%s,%s],[%s,%s,%s]],'
              '"vel_cov":[[%s,%s,%s],[%s,%s,%s],[%s,%s,%s]],"age":%s,"status":%s,"quality":%s,"reset_counter":%s,'
              '"body":%s,"wall":%s}')
_f = float.__repr__  # what json writes for a float (a TypeError for anything else: then the generic codec)


def _fast_state_doc(body: "_Body", est: TrackEstimate, wall: float) -> bytes:
    """Return the same bytes as ``Bridge._state_doc``, formatted directly (~5 us instead of ~15 per sample).

    Every float goes through ``float.__repr__``, as json's encoder does; any other type, a non-finite value
    (json refuses them: the generic codec raises its ValueError) or an unknown status falls back to the codec.
    A float's repr costs ~0.4 us (a shortest round-trip conversion); a track's covariances repeat one float object
    on each diagonal and one zero object off them (``Track._estimate``), so each of those is written once: the
    check is on identity (the same object has the same repr; equal values are not enough: 0.0 and -0.0).
    """
    try:
        (p0, p1, p2), (v0, v1, v2) = est.pos, est.vel
        (a0, a1, a2), (a3, a4, a5), (a6, a7, a8) = est.pos_cov
        (b0, b1, b2), (b3, b4, b5), (b6, b7, b8) = est.vel_cov
        if a0 is a4 is a8 and b0 is b4 is b8 and a1 is a2 is a3 is a5 is a6 is a7 is b1 is b2 is b3 is b5 is b6 is b7:
            # a track's own estimate: P (x) I3, one float object on each diagonal and one zero object off them
            ta, tb, tz = _f(a0), _f(b0), _f(a1)
            nums = (_f(est.t), _f(p0), _f(p1), _f(p2), _f(v0), _f(v1), _f(v2), ta, tz, tz, tz, ta, tz, tz, tz, ta,
                    tb, tz, tz, tz, tb, tz, tz, tz, tb, _f(est.age_s), _f(wall))
        else:
            nums = (_f(est.t), _f(p0), _f(p1), _f(p2), _f(v0), _f(v1), _f(v2),
                    _f(a0), _f(a1), _f(a2), _f(a3), _f(a4), _f(a5), _f(a6), _f(a7), _f(a8),
                    _f(b0), _f(b1), _f(b2), _f(b3), _f(b4), _f(b5), _f(b6), _f(b7), _f(b8), _f(est.age_s), _f(wall))
        quality, reset = est.quality, est.reset_counter
        if "n" in "".join(nums) or type(quality) is not int or type(reset) is not int:
            raise TypeError  # nan, inf (json refuses them); a bool or an int subclass (json may write it otherwise)
        doc = _STATE_FMT % (*nums[:26], _STATUS_JSON[est.status], quality, reset, body.body_json, nums[26])
    except (TypeError, ValueError, KeyError):
        return Bridge._state_doc(body, est, wall)
    return doc.encode()


def _refuse(exc: MalformedPose) -> Callable[[bytes], PoseSample]:
    def parse(payload: bytes) -> PoseSample:
        raise exc
    return parse


@dataclass(frozen=True)
class Route:
    """Where one body's estimates go.

    body : mocap rigid-body name (subscribes ``mocap/<body>/pose``).
    vehicle_url : pymavlink URL of the vehicle (e.g. ``udpout:127.0.0.1:14580``).
    sysid : MAVLink system id to send as (the vehicle's own).
    vehicle_name : the ``<vehicle>`` of ``kickflight/<vehicle>/state`` (default: the body name).
    """

    body: str
    vehicle_url: str
    sysid: int = 1
    vehicle_name: str = ""

    @property
    def state_key(self) -> str:
        """Return the zenoh key the filtered state is published on."""
        return f"kickflight/{self.vehicle_name or self.body}/state"


@dataclass
class BodyStats:
    """Counters of one body since start (read them, do not write)."""

    received: int = 0  # payloads that arrived
    malformed: int = 0  # payloads dropped as not CONTRACT.md poses
    stale: int = 0  # samples older than the track (reordered, duplicated)
    rejected: int = 0  # samples gated out as outliers
    sent: int = 0  # MAVLink estimates sent to the vehicle
    coasted: int = 0  # estimates sent from prediction only
    tracks: int = 0  # tracks started (1 + re-acquisitions)
    lost: int = 0  # times the track was declared lost
    errors: int = 0  # unexpected failures while processing (reported, never raised into zenoh)
    published: int = 0  # state payloads published (only while a subscriber matches the state key)
    status: str = "lost"


@dataclass
class _Body:
    route: Route
    track: Track
    link: VehicleLink
    state_pub: zenoh.Publisher
    lock: threading.Lock = field(default_factory=threading.Lock)
    stats: BodyStats = field(default_factory=BodyStats)
    last_wall: float = -math.inf  # clock() when the latest sample was processed
    last_t: float = -math.inf  # that sample's t
    dt_ema: float = 1.0 / 120.0  # mean sample interval (s, sample clock)
    warned: dict = field(default_factory=dict)  # kind -> (last warning clock, suppressed count)
    body_json: str = ""  # the body name as a JSON string literal, as the state codec writes it
    state_wanted: bool = False  # a subscriber matches the state key (zenoh's matching status, kept by a listener)
    state_listener: "zenoh.MatchingListener[None] | None" = None  # that listener, undeclared by stop()

    def __post_init__(self) -> None:
        self.body_json = json.dumps(self.route.body)


class Bridge:
    """Filter mocap poses of several bodies and forward them; ``start``, then ``stop``.

    Parameters
    ----------
    session : open zenoh session (not closed here).
    routes : one ``Route`` per body.
    config : filter tuning shared by every track.
    message : "odometry" or "vision".
    speed : sample-clock seconds per wall second (the emulator's --speed).
    dispatch : "callback" (process on zenoh's thread) or "thread" (hand to a worker).
    tick_s : watchdog period (s, wall).
    heartbeat_s : HEARTBEAT period per vehicle link (s, wall).
    log : where warnings and track events go (one line each).
    clock : wall clock for gaps and rate limits (s, monotonic).
    signing_key : the vehicles' MAVLink 2 signing key (32 bytes), or None: estimates go unsigned.
    """

    def __init__(self, session: zenoh.Session, routes: Sequence[Route], *, config: FilterConfig | None = None,
                 message: str = "odometry", speed: float = 1.0, dispatch: str = "callback", tick_s: float = 0.01,
                 heartbeat_s: float = 1.0, log: Callable[[str], object] = sys.stderr.write,
                 clock: Callable[[], float] = time.monotonic, signing_key: bytes | None = None) -> None:
        if dispatch not in DISPATCH:
            raise InputError(f"--dispatch: {dispatch!r}: choose from {', '.join(DISPATCH)}")
        if not (math.isfinite(speed) and speed > 0):
            raise InputError(f"--speed: must be a positive number, got {speed}")
        names = [r.body for r in routes]
        if not routes or len(set(names)) != len(names):
            raise InputError(f"--body: need distinct body names, got {names}")
        self._session = session
        self._routes = tuple(routes)
        self._config = config or FilterConfig()
        self._message = message
        self._speed = float(speed)
        self._dispatch = dispatch
        self._tick_s = tick_s
        self._heartbeat_s = heartbeat_s
        self._log = log
        self._clock = clock
        self._signing_key = signing_key
        self._bodies: dict[str, _Body] = {}
        self._by_frame_name: dict[bytes, _Body] = {}  # a frame record's 16-byte name -> body (names that fit)
        self._subs: list = []
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    # -- lifecycle ---------------------------------------------------------
    def start(self) -> "Bridge":
        """Open the vehicle links, declare publishers and subscribers, start the watchdog; return self."""
        try:
            for r in self._routes:
                link = VehicleLink(r.vehicle_url, sysid=r.sysid, message=self._message, signing_key=self._signing_key)
                body = _Body(r, Track(self._config), link, self._session.declare_publisher(r.state_key))
                self._bodies[r.body] = body
            for b in self._bodies.values():
                self._watch_state_subscribers(b)
                with contextlib.suppress(ValueError):  # a longer name cannot be in a frame: per-body keys only
                    self._by_frame_name[frame_name(b.route.body)] = b
                b.link.heartbeat()
            self._start_thread(self._watchdog, "bridge-watchdog")
            if self._dispatch == "thread":
                self._start_thread(self._worker, "bridge-worker")
            for b in self._bodies.values():
                for fmt, parse in ((PoseFormat.JSON, parse_pose), (PoseFormat.BINARY, parse_pose_binary)):
                    # indirect=False: the callback runs on zenoh's receiving thread; zenoh-python's default hands
                    # each sample to a Python thread of its own per subscriber (a wake-up and a context switch per
                    # sample, ten threads contending for the GIL with ten bodies: ~40 % more CPU per sample)
                    handler = zenoh.handlers.Callback(self._handler(b, parse), indirect=False)
                    self._subs.append(self._session.declare_subscriber(pose_key(b.route.body, fmt), handler))
            handler = zenoh.handlers.Callback(self._frame_handler(), indirect=False)
            self._subs.append(self._session.declare_subscriber(FRAME_KEY, handler))
        except BaseException:
            self.stop()
            raise
        return self

    def _start_thread(self, target: Callable[[], None], name: str) -> None:
        th = threading.Thread(target=target, name=name, daemon=True)
        th.start()
        self._threads.append(th)

    def stop(self) -> None:
        """Undeclare subscribers, stop the threads, close links (idempotent)."""
        self._stop.set()
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        self._queue.put(None)
        for th in self._threads:
            th.join(2.0)
        self._threads.clear()
        for b in self._bodies.values():
            with b.lock:  # a callback or tick in flight finishes first; later ones see _stop and return
                if b.state_listener is not None:
                    b.state_listener.undeclare()
                b.state_pub.undeclare()
                b.link.close()
        self._bodies.clear()
        self._by_frame_name.clear()

    @staticmethod
    def _watch_state_subscribers(body: _Body) -> None:
        """Keep ``body.state_wanted`` equal to "a subscriber matches the state key" (zenoh's matching status).

        Formatting a state payload costs ~10 us a sample (the shortest repr of ten doubles; 36 ms of CPU a second
        at 10 x 360 Hz), so nobody's state is formatted for no one. The listener is declared before the status is
        read, so a subscriber that arrives in between is not missed.
        """
        def on_matching(status: zenoh.MatchingStatus) -> None:
            body.state_wanted = status.matching  # a bool store: atomic under the GIL, no lock (no zenoh object)

        body.state_listener = body.state_pub.declare_matching_listener(
            zenoh.handlers.Callback(on_matching, indirect=False))  # on zenoh's thread: no Python thread per body
        status: object = body.state_pub.matching_status  # a MatchingStatus (zenoh 1.10; its stub says a bool)
        body.state_wanted = bool(getattr(status, "matching", status))

    def stats(self) -> dict[str, BodyStats]:
        """Return a copy of every body's counters."""
        return {name: BodyStats(**vars(b.stats)) for name, b in self._bodies.items()}

    # -- sample path -------------------------------------------------------
    def _handler(self, body: _Body, parse: Callable[[bytes], PoseSample]) -> Callable[[zenoh.Sample], None]:
        if self._dispatch == "callback":
            def on_sample(sample: zenoh.Sample) -> None:
                self._process(body, sample.payload.to_bytes(), parse)
        else:
            q = self._queue

            def on_sample(sample: zenoh.Sample) -> None:
                q.put((self._process, body, sample.payload.to_bytes(), parse))
        return on_sample

    def _frame_handler(self) -> Callable[[zenoh.Sample], None]:
        if self._dispatch == "callback":
            def on_frame(sample: zenoh.Sample) -> None:
                self._process_frame(sample.payload.to_bytes())
        else:
            q = self._queue

            def on_frame(sample: zenoh.Sample) -> None:
                q.put((self._process_frame, sample.payload.to_bytes()))
        return on_frame

    def _worker(self) -> None:
        q = self._queue
        while True:
            item = q.get()
            if item is None:
                return
            item[0](*item[1:])

    def _process_frame(self, payload: bytes) -> None:
        try:
            records = split_frame(payload)
        except MalformedPose as exc:  # no body can be told apart: every body lost this frame's sample
            for body in list(self._bodies.values()):  # a copy: stop() may be clearing the dict meanwhile
                self._process(body, payload, _refuse(exc))
            return
        by_name = self._by_frame_name
        for name, pose in records:
            named = by_name.get(name)
            if named is not None:  # other bodies of the lab's frame belong to other bridges
                self._process(named, pose, parse_pose_binary)

    def _process(self, body: _Body, payload: bytes, parse: Callable[[bytes], PoseSample]) -> None:
        st = body.stats
        try:
            with body.lock:
                if self._stop.is_set():
                    return
                st.received += 1
                try:
                    s = parse(payload)
                except MalformedPose as exc:
                    st.malformed += 1
                    self._warn(body, "malformed", f"dropped malformed pose ({exc})", st.malformed)
                    return
                est = body.track.update(s)
                if est is None:
                    st.stale += 1
                    return
                if 0.0 < s.t - body.last_t < 1.0:
                    body.dt_ema += 0.05 * (s.t - body.last_t - body.dt_ema)
                body.last_t = s.t
                body.last_wall = self._clock()
                if not est.accepted:
                    st.rejected += 1
                    self._warn(body, "rejected", "gated out an outlier sample (marker swap or jump?)", st.rejected)
                if est.reset_counter + 1 != st.tracks:
                    st.tracks = est.reset_counter + 1
                    text = f"track {'acquired' if st.tracks == 1 else 're-acquired'} at t={s.t:.3f} s"
                    # a flickering source restarts unconfirmed tracks every sample: rate-limit all but the first
                    if st.tracks == 1:
                        self._log(f"bridge: {body.route.body}: {text}\n")
                    else:
                        self._warn(body, "track", text, st.tracks)
                self._emit(body, est)
        except Exception as exc:  # noqa: BLE001 - never raise into zenoh's thread; count and report
            st.errors += 1
            self._warn(body, "error", f"internal error {type(exc).__name__}: {exc}", st.errors)

    def _emit(self, body: _Body, est: TrackEstimate) -> None:
        st = body.stats
        if est.status in _SENT_STATUSES:
            body.link.send(est)
            st.sent += 1
            if not est.accepted:
                st.coasted += 1
        st.status = _STATUS_TEXT[est.status]  # not .value: an enum's value is a descriptor lookup, ~0.3 us a sample
        if body.state_wanted:  # after the datagram: off its path
            body.state_pub.put(_fast_state_doc(body, est, time.time()))
            st.published += 1

    @staticmethod
    def _state_doc(body: _Body, est: TrackEstimate, wall: float) -> bytes:
        """Return the state payload through the generic JSON codec (the reference ``_fast_state_doc`` matches)."""
        return encode_state({
            "t": est.t, "pos": list(est.pos), "vel": list(est.vel),
            "pos_cov": [list(r) for r in est.pos_cov], "vel_cov": [list(r) for r in est.vel_cov],
            "age": est.age_s, "status": est.status.value, "quality": est.quality,
            "reset_counter": est.reset_counter, "body": body.route.body, "wall": wall,
        })

    def _warn(self, body: _Body, kind: str, text: str, total: int) -> None:
        now = self._clock()
        last, suppressed = body.warned.get(kind, (-math.inf, 0))
        if now - last < _WARN_EVERY_S:
            body.warned[kind] = (last, suppressed + 1)
            return
        body.warned[kind] = (now, 0)
        more = f"; {suppressed} more since last warning" if suppressed else ""
        self._log(f"bridge: {body.route.body}: {text} [{total} so far{more}]\n")

    # -- watchdog: coasting, loss, heartbeats ------------------------------
    def _watchdog(self) -> None:
        next_hb = self._clock() + self._heartbeat_s
        while not self._stop.wait(self._tick_s):
            now = self._clock()
            for body in list(self._bodies.values()):
                try:
                    self._check(body, now, heartbeat=now >= next_hb)
                except Exception as exc:  # noqa: BLE001 - the watchdog must outlive any one failure
                    body.stats.errors += 1
                    self._warn(body, "error", f"watchdog error {type(exc).__name__}: {exc}", body.stats.errors)
            if now >= next_hb:
                next_hb = now + self._heartbeat_s

    def _check(self, body: _Body, now: float, heartbeat: bool = False) -> None:
        if not heartbeat and (now - body.last_wall) * self._speed <= max(3.0 * body.dt_ema, 0.015):
            # samples are flowing: nothing to do, and no lock taken, so the tick never makes a pose callback
            # wait for it (read without the lock: a stale value only defers the locked check to the next tick)
            return
        with body.lock:
            if self._stop.is_set():  # stop() is undeclaring (or has undeclared) the publisher: hands off
                return
            if heartbeat:
                body.link.heartbeat()
            track = body.track
            if track.status is TrackStatus.LOST or body.last_wall == -math.inf:
                return
            gap = (now - body.last_wall) * self._speed  # sample-clock seconds without a sample
            if gap <= max(3.0 * body.dt_ema, 0.015):
                return
            est = track.predict(body.last_t + gap)
            if est is None:
                return
            if est.status is TrackStatus.LOST:
                body.stats.lost += 1
                self._log(f"bridge: {body.route.body}: track lost (no accepted sample for {est.age_s:.3f} s)\n")
            self._emit(body, est)
