"""Lockstep with the host's setpoint stream: a starved host slows the emulated vehicle instead of flying late.

PX4 SITL's lockstep holds the flight stack until its simulator has answered. Our vehicle's other party is the
host: in OFFBOARD it streams a setpoint per camera frame (30 Hz of vehicle time; the host follows the vehicle's
clock). On a busy machine the host can fall behind that clock, and a vehicle that runs on flies the last
setpoint past its time: the flight then measures the machine, not the controller. In lockstep, vehicle time
stands still while the newest setpoint is more than ``LEAD_S`` of vehicle time old, so the stream is never
behind by more than that (``firmware_model.loop.WallSchedule`` does the standing; the vehicle keeps sending
its telemetry, at its standing time, so the host hears a vehicle that waits).

With the mocap bridge in the loop (`hil emulate --mocap zenoh`: the vehicle publishes its virtual mocap, the bridge
filters it and sends ODOMETRY back) the bridge is the vehicle's other party too, as a simulator is PX4 SITL's:
once its estimates flow, vehicle time also stands still while the newest one is more than ``VISION_LEAD_S`` of
vehicle time old, in every mode, so a starved bridge slows the vehicle instead of starving its estimator ("no
local position" at load 10).

A stream the host stopped on purpose (a failsafe, the end of the replay, a host that died) is not waited for
longer than ``WAIT_S`` of wall time: then the vehicle runs on, and its own offboard-loss failsafe
(COM_OF_LOSS_T) is its to take, as on a real vehicle. Outside OFFBOARD nothing is waited for.

Not for a link with an injected latency (`hil emulate --latency-ms`): that latency is counted in vehicle time,
so a held vehicle holds its delayed datagrams too and the host hears nothing while it waits; and a stream on
time is already two latencies behind (50 ms: held on most frames). `hil fly` injects none.

Used by `hil emulate --lockstep` (and so by `hil fly --vehicle emulated`) and by the in-process vehicle of the
tests (tests/memory_link.py), which adds a rule of its own for datagrams the host has not read.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Protocol

from firmware_model.px4.commander import Commander
from firmware_model.wire.px4 import Px4Mode

LEAD_S = 0.1  # s of vehicle time the vehicle may run past the host's newest setpoint (3 frames at 30 Hz)
VISION_LEAD_S = 0.05  # s of vehicle time it may run past the newest external estimate (5 frames of 100 Hz mocap)
WAIT_S = 2.0  # s of wall time one wait for a stream that fell behind may last


class VehicleClock(Protocol):
    """What lockstep reads of the vehicle: its time."""

    @property
    def t(self) -> float:
        """The vehicle's time, s."""
        ...


@dataclass
class SetpointLockstep:
    """``hold()`` for the vehicle's schedule: true while an OFFBOARD stream is behind (for at most WAIT_S)."""

    commander: Commander
    clock: VehicleClock  # the vehicle (its time)
    vision_t: Callable[[], float | None] | None = None  # vehicle time of the newest external estimate (None: none)
    waits: int = 0  # times the vehicle stood for the stream
    stood_s: float = 0.0  # s of wall time it stood, in all
    _since: float | None = field(default=None, repr=False)  # wall time the current wait began

    def behind(self) -> bool:
        """True when the vehicle is in OFFBOARD and its newest setpoint is more than LEAD_S of vehicle time old, or
        its newest external estimate is more than VISION_LEAD_S old."""
        cmd = self.commander
        last = cmd.setpoint_t
        if cmd.mode is Px4Mode.OFFBOARD and last is not None and self.clock.t - last > LEAD_S:
            return True
        seen = self.vision_t() if self.vision_t is not None else None
        return seen is not None and self.clock.t - seen > VISION_LEAD_S

    def __call__(self) -> bool:
        now = time.monotonic()
        if not self.behind():
            self._end(now)
            return False
        if self._since is None:
            self._since, self.waits = now, self.waits + 1
        # past WAIT_S: a stream stopped on purpose; run on (until it is caught up again)
        return now - self._since < WAIT_S

    def _end(self, now: float) -> None:
        if self._since is not None:
            self.stood_s += min(now - self._since, WAIT_S)
            self._since = None
