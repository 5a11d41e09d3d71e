"""The emulated vehicle's motion capture: its true pose, noisy and late, on zenoh ``mocap/<body>/pose``.

What an 8-camera OptiTrack gives the lab (the paper's set-up), reduced to the
four properties that matter to the flight loop: rate (120 Hz default, the
Motive default frame rate), position noise (0.5 mm std per axis, OptiTrack's
typical sub-millimetre residual), latency and dropouts (occluded frames).
The vehicle calls ``maybe_publish`` from its physics loop with simulation
time; the sample's ``t`` is that time, so a sped-up emulator publishes a
sped-up but identical stream.

Payload (docs/CONTRACT.md): UTF-8 JSON ``{"t": s, "pos": [x, y, z],
"quat": [w, x, y, z]}``, lab frame (z up, metres). Only the position is
noisy; the attitude is passed through (the bridge filters position only).

The session comes from ``firmware_model.wire.zenoh_session`` (the one place that
reads ``--zenoh-config``); this module imports nothing from ``hil`` or
``mocap_bridge``.
"""

from __future__ import annotations

import collections
import math
import random
from dataclasses import dataclass
from typing import Iterable, Sequence

from firmware_model.wire.pose import encode_pose
from firmware_model.wire.zenoh_session import Endpoints, default_endpoints, open_session
from trajectories.errors import InputError


@dataclass(frozen=True)
class MocapModel:
    """How the virtual mocap degrades the truth.

    rate_hz : samples per second of simulation time (Motive default 120).
    noise_m : Gaussian position noise, standard deviation per axis (m).
    latency_s : delay between the instant sampled and its publication (s, sim time).
    dropouts : ((start_s, end_s), ...) sim-time windows in which no frame is published.
    """

    rate_hz: float = 120.0
    noise_m: float = 0.0005
    latency_s: float = 0.0
    dropouts: tuple[tuple[float, float], ...] = ()

    @staticmethod
    def create(rate_hz: float, noise_m: float, latency_s: float, dropouts: Iterable[Sequence[float]]) -> "MocapModel":
        """Return a validated model; InputError names the bad field."""
        windows: list[tuple[float, float]] = []
        for i, win in enumerate(dropouts):
            if len(win) != 2:
                raise InputError(f"virtual mocap: dropouts[{i}]: need (start_s, end_s), got {tuple(win)!r}")
            a, b = float(win[0]), float(win[1])
            if not (math.isfinite(a) and math.isfinite(b) and b > a):
                raise InputError(f"virtual mocap: dropouts[{i}]: end must be after start, got ({a}, {b})")
            windows.append((a, b))
        if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 10000.0):
            raise InputError(f"virtual mocap: rate_hz: must be in (0, 10000], got {rate_hz}")
        if not (math.isfinite(noise_m) and noise_m >= 0.0):
            raise InputError(f"virtual mocap: noise_m: must be >= 0, got {noise_m}")
        if not (math.isfinite(latency_s) and latency_s >= 0.0):
            raise InputError(f"virtual mocap: latency_s: must be >= 0, got {latency_s}")
        return MocapModel(float(rate_hz), float(noise_m), float(latency_s), tuple(sorted(windows)))


class VirtualMocap:
    """Publish a body's true pose with noise, latency and dropouts, at a fixed sim-time rate.

    Parameters
    ----------
    body : rigid-body name; publishes ``mocap/<body>/pose``.
    zenoh_config : zenoh JSON5 file (``--zenoh-config``) or None for a default peer.
    rate_hz, noise_m, latency_s, dropouts : see ``MocapModel``.
    seed : noise seed (reproducible runs).
    session : an open zenoh session to publish on instead of opening one (not closed here).
    instance : without ``zenoh_config``, listen on this hil instance's loopback rendezvous port
               (``wire.zenoh_session.default_endpoints``); None: an unconnected loopback peer.
    """

    def __init__(
        self,
        body: str,
        zenoh_config: str | None = None,
        rate_hz: float = 120.0,
        noise_m: float = 0.0005,
        latency_s: float = 0.0,
        dropouts: Iterable[Sequence[float]] = (),
        *,
        seed: int = 0,
        session=None,
        instance: int | None = None,
    ) -> None:
        if not body or "/" in body or any(c in body for c in "*$?#"):
            raise InputError(f"virtual mocap: body: {body!r} is not a valid zenoh key chunk")
        self.model = MocapModel.create(rate_hz, noise_m, latency_s, dropouts)
        self.body = body
        self.key = f"mocap/{body}/pose"
        self._period = 1.0 / self.model.rate_hz
        self._next_due = -math.inf
        self._rng = random.Random(seed)
        self._pending: collections.deque[tuple[float, bytes]] = collections.deque()
        self._own_session = session is None
        # without a file: instance N's loopback rendezvous port, no scouting (wire/zenoh_session.py)
        defaults: Endpoints = {}
        if zenoh_config is None and instance is not None:
            defaults = default_endpoints("mocap", instance)
        self._session = open_session(zenoh_config, **defaults) if session is None else session
        self._publisher = self._session.declare_publisher(self.key)
        self.published = 0  # samples put on zenoh
        self.dropped = 0  # samples suppressed by a dropout window
        self._closed = False

    def _in_dropout(self, t: float) -> bool:
        for a, b in self.model.dropouts:
            if a <= t < b:
                return True
            if a > t:
                return False
        return False

    def maybe_publish(self, t: float, pos: Sequence[float], quat: Sequence[float]) -> int:
        """Sample the pose if a frame is due at sim time ``t``, publish what has aged past latency.

        Returns the number of samples put on zenoh by this call (usually 0 or 1).
        Cheap when nothing is due: two float comparisons.
        """
        pending = self._pending
        if t < self._next_due and not (pending and pending[0][0] <= t):
            return 0
        if t >= self._next_due:
            # next frame on the fixed grid; a long gap in calls restarts the grid instead of bursting
            self._next_due = self._next_due + self._period if t - self._next_due < self._period else t + self._period
            if self._in_dropout(t):
                self.dropped += 1
            else:
                s = self.model.noise_m
                g = self._rng.gauss
                noisy = (pos[0] + g(0.0, s), pos[1] + g(0.0, s), pos[2] + g(0.0, s)) if s > 0.0 else pos
                pending.append((t + self.model.latency_s, encode_pose(t, noisy, quat)))
        n = 0
        while pending and pending[0][0] <= t:
            self._publisher.put(pending.popleft()[1])
            n += 1
        self.published += n
        return n

    @property
    def next_due_t(self) -> float:
        """Return the sim time (s) of the next thing ``maybe_publish`` would do: a frame or a delayed release.

        A caller that steps physics in batches can step to this instant instead
        of calling every tick; with ``latency_s`` > 0 the releases fall between frames.
        """
        return min(self._next_due, self._pending[0][0]) if self._pending else self._next_due

    def close(self) -> None:
        """Undeclare the publisher and close the session if this object opened it (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._pending.clear()
        try:
            self._publisher.undeclare()
        finally:
            if self._own_session:
                self._session.close()

    def __enter__(self) -> "VirtualMocap":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
