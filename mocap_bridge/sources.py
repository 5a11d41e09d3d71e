"""Real motion-capture systems -> zenoh ``mocap/<body>/pose``, through the ``motioncapture`` package.

``motioncapture`` (IMRCLab/libmotioncapture, the library Crazyswarm uses)
speaks OptiTrack NatNet, Vicon DataStream, Qualisys RT and VRPN behind one
API: ``connect(type, {"hostname": ...})``, then ``waitForNextFrame()`` (which
releases the GIL while it blocks) and ``rigidBodies`` (name -> position,
rotation). Its ``mock`` system returns fixed bodies given as
``{"rigid_bodies": "name(x,y,z,qw,qx,qy,qz)", "frequency": "100"}``; that is
what tests use.

The library gives no frame timestamp to Python, so a sample's ``t`` is the
host's ``time.time()`` when the frame arrived. The mocap system must stream
z-up (Motive: Streaming > Up Axis = Z; Vicon and Qualisys are z-up by
default): the lab frame is z-up and nothing here guesses otherwise.
A frame without the body (occluded) publishes nothing: the bridge coasts.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TYPE_CHECKING, Callable

from firmware_model.wire.pose import (
    PoseFormat,
    encode_frame_binary,
    encode_pose,
    encode_pose_binary,
    frame_name,
    pose_key,
)
from trajectories.errors import InputError

if TYPE_CHECKING:
    import motioncapture
    import zenoh

SYSTEMS = ("optitrack", "vicon", "qualisys", "vrpn", "mock")


def mock_spec(body: str, pos: tuple[float, float, float], rate_hz: float) -> dict[str, str]:
    """Return the ``motioncapture.connect('mock', ...)`` options for one fixed body."""
    x, y, z = pos
    return {"rigid_bodies": f"{body}({x},{y},{z},1,0,0,0)", "frequency": str(int(round(rate_hz)))}


def _pose(rb: motioncapture.RigidBody) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Return (position, quaternion w, x, y, z) of a ``motioncapture`` rigid body as Python floats."""
    p, r = rb.position, rb.rotation
    return (float(p[0]), float(p[1]), float(p[2])), (float(r.w), float(r.x), float(r.y), float(r.z))


class MotionCaptureSource:
    """Read one rigid body from a motion-capture system on a thread and publish it on zenoh.

    Parameters
    ----------
    system : one of ``SYSTEMS``.
    host : the mocap server's hostname or IP (ignored by ``mock``).
    body : rigid-body name as the mocap system calls it; publishes ``mocap/<body>/pose``.
    session : open zenoh session to publish on.
    options : extra ``motioncapture.connect`` options (``mock`` uses ``mock_spec``).
    fmt : ``PoseFormat`` of the payloads (binary goes on ``mocap/<body>/pose/bin``; frame puts every rigid
        body of each frame on ``mocap/frame/bin``).
    """

    def __init__(self, system: str, host: str | None, body: str, session: zenoh.Session,
                 options: dict[str, str] | None = None, clock: Callable[[], float] = time.time,
                 fmt: PoseFormat = PoseFormat.JSON) -> None:
        if system not in SYSTEMS:
            raise InputError(f"--system: {system!r}: choose from {', '.join(SYSTEMS)}")
        if system != "mock" and not host:
            raise InputError(f"--host: required with --system {system}")
        import motioncapture  # lazy: motioncapture (native SDKs), only when this runs

        cfg = {"hostname": host or "localhost", **(options or {})}
        try:
            self._mc = motioncapture.connect(system, cfg)
        except RuntimeError as exc:
            raise InputError(f"--system {system} --host {host}: cannot connect: {exc}") from None
        self.system = system
        self.body = body
        self._clock = clock
        self._encode = encode_pose_binary if fmt is PoseFormat.BINARY else encode_pose
        self._frame = fmt is PoseFormat.FRAME  # every body of the system in one payload, not only ``body``
        self._skipped: set[str] = set()  # bodies whose names do not fit a frame record (reported once)
        self._pub = session.declare_publisher(pose_key(body, fmt))
        # the reader thread puts, stop() undeclares: never at once (a put during undeclare raises
        # "Already mutably borrowed"), even when the thread outlives stop()'s join, blocked in the SDK
        self._pub_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"mocap-{system}", daemon=True)
        self.frames = 0  # frames received from the system
        self.published = 0  # samples of our body put on zenoh
        self.error: str | None = None

    def start(self) -> None:
        """Start reading frames on a daemon thread."""
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._mc.waitForNextFrame()
                now = self._clock()
                self.frames += 1
                if self._frame:
                    payload = self._frame_payload(now)
                else:
                    rb = self._mc.rigidBodies.get(self.body)
                    if rb is None:
                        continue
                    payload = self._encode(now, *_pose(rb))
                with self._pub_lock:
                    if self._stop.is_set():
                        return
                    self._pub.put(payload)
                self.published += 1
        except Exception as exc:  # SDKs report a dropped connection as RuntimeError; zenoh as ZError
            if not self._stop.is_set():
                self.error = f"{type(exc).__name__}: {exc}"
                sys.stderr.write(f"bridge: {self.system} source stopped: {self.error}\n")

    def _frame_payload(self, now: float) -> bytes:
        """Return one ``mocap/frame/bin`` payload of every rigid body in the frame whose name fits a frame record."""
        poses = []
        for name, rb in self._mc.rigidBodies.items():
            try:
                frame_name(name)
            except ValueError as exc:
                if name not in self._skipped:  # said once per body, not per frame
                    self._skipped.add(name)
                    sys.stderr.write(f"bridge: {self.system}: not in frames: {exc}\n")
                continue
            poses.append((name, now, *_pose(rb)))
        return encode_frame_binary(poses)

    def stop(self, timeout: float = 1.0) -> None:
        """Stop the reader; a system that sends no frames may leave its blocked daemon thread behind."""
        self._stop.set()
        if self._thread.ident is not None:  # started
            self._thread.join(timeout)
        with self._pub_lock:
            self._pub.undeclare()
