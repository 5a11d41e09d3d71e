"""How a fly session comes down: land (after a hold, for a "hold" failsafe), confirm, disarm; bounded.

Every way out of the air goes through here. The wait is bounded twice, in
vehicle time and in host time (a vehicle whose clock stalled still ends the
session). While landing, a second interrupt (Ctrl-C) force-disarms at once
(a forced disarm: the vehicle drops, the operator's call). A vehicle that touched down but stays armed is
disarmed after ``disarm_after_landed_s`` (PX4 does it itself with
COM_DISARM_LAND; a vehicle configured otherwise still ends disarmed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Protocol

from firmware_model.wire.mavlink import LANDED_ON_GROUND, LANDED_UNDEFINED, MAV_RESULT_ACCEPTED
from hil.vehicle.interface import FlightMode, Vehicle
from trajectories.errors import FlightAborted

if TYPE_CHECKING:
    from hil.session.scheduler import SessionClock


@dataclass(frozen=True)
class LandingBounds:
    """Bounds of coming down, in vehicle seconds unless named wall."""

    land_s: float = 20.0  # landed and disarmed (1 m at 0.4 m/s + COM_DISARM_LAND, with room)
    land_wall_s: float = 30.0  # the same bound on the host clock
    disarm_after_landed_s: float = 3.0  # on the ground but still armed this long -> disarm
    failsafe_hold_s: float = 10.0  # a "hold" failsafe hovers this long (or until Ctrl-C), then lands


class Interrupts:
    """Counts Ctrl-C / SIGTERM; the signal handler only increments, the session acts."""

    def __init__(self) -> None:
        self.count = 0
        self.signals: list[str] = []

    def request(self, name: str = "SIGINT") -> None:
        """Record one interrupt (called from a signal handler)."""
        self.count += 1
        self.signals.append(name)


class LandingRecord(Protocol):
    """What a landing records on the session's ``hil.session.outcome.Outcome`` (which imports this module)."""

    phase: str
    lost: str | None
    landed: bool
    disarmed: bool


class Landing:
    """Brings one vehicle down through the ``hil.vehicle.interface.Vehicle`` interface; records landed/disarmed on
    ``outcome``."""

    def __init__(self, client: Vehicle, clock: SessionClock, interrupts: Interrupts, outcome: LandingRecord, *,
                 bounds: LandingBounds = LandingBounds(), vehicle_alive: Callable[[], str | None] = lambda: None,
                 log: Callable[[str], None] = lambda line: None) -> None:
        self.client = client
        self.clock = clock
        self.interrupts = interrupts
        self.outcome = outcome
        self.bounds = bounds
        self.vehicle_alive = vehicle_alive
        self.log = log

    def bring_down(self, action: str, reason: str) -> None:
        """End an interrupted flight by ``action``: "land", "hold" (then land), "abort" (cannot wait), "none"."""
        if action == "none":
            if self.client.status().armed and not self.vehicle_alive():  # armed on the ground: disarm
                try:
                    self.client.arm(False)
                    self.log("fly: disarmed (on the ground)")
                except FlightAborted as exc:
                    self.log(f"fly: disarm: {exc}")
            return
        self.log(f"fly: {reason}")
        if action == "abort":
            # The vehicle cannot be commanded (link lost, emulator gone): one land request, no wait.
            self.client.land_start()
            self.outcome.lost = reason
            return
        try:
            if action == "hold":
                self.hold()
            self.outcome.phase = "land"
            self.land()
        except FlightAborted as exc:  # no ACK to LAND: say why the vehicle stopped answering, if we know
            self.outcome.lost = self.vehicle_alive() or str(exc)
            self.log(f"fly: landing: {exc}")

    def hold(self) -> None:
        """HOLD for ``failsafe_hold_s`` (Ctrl-C lands sooner); return at once if the vehicle refuses HOLD."""
        since = time.monotonic()
        result = self.client.set_mode(FlightMode.HOLD)
        if result != MAV_RESULT_ACCEPTED:
            reason = self.client.reason_since(since)
            said = f" (vehicle says: {reason!r})" if reason else ""
            self.log(f"fly: HOLD refused by the vehicle: {self.client.result_name(result)}{said}: landing instead")
            return
        self.log(f"fly: HOLD; Ctrl-C lands now, else landing in {self.bounds.failsafe_hold_s:g} s")
        seen = self.interrupts.count
        end = self.clock.now() + self.bounds.failsafe_hold_s
        while self.clock.now() < end and self.interrupts.count == seen and not self.vehicle_alive():
            time.sleep(0.02)

    def land(self) -> None:
        """Command LAND and wait (bounded) until landed and disarmed; a second interrupt force-disarms."""
        out = self.outcome
        out.phase = "land"
        self.log(f"fly: land (vehicle time {self.clock.now():.2f} s)")  # the phase line follows the way down
        result = self.client.land_and_wait()
        if result != MAV_RESULT_ACCEPTED:
            result = self.client.set_mode(FlightMode.LAND)
            if result != MAV_RESULT_ACCEPTED:
                self.log(f"fly: LAND refused by the vehicle: {self.client.result_name(result)}")
        b = self.bounds
        end = self.clock.now() + b.land_s
        wall_end = time.monotonic() + b.land_wall_s
        landed_since: float | None = None
        disarm_sent = forced = dropped = False
        while True:
            s = self.client.status()
            now = self.clock.now()
            out.landed = s.landed_state == LANDED_ON_GROUND and not dropped
            if out.landed and landed_since is None:
                landed_since = now
                self.log(f"fly: landed (vehicle time {now:.2f} s)")
            if not s.armed and (s.landed_state in (LANDED_ON_GROUND, LANDED_UNDEFINED) or dropped):
                # a vehicle force-disarmed in the air fell: disarmed, but it did not land
                out.disarmed = True
                out.landed = not dropped
                self.log(f"fly: disarmed (vehicle time {now:.2f} s)")
                return
            if self.interrupts.count >= 2 and not forced:
                forced = True
                dropped = s.landed_state != LANDED_ON_GROUND
                self.log("fly: second interrupt: force disarm" + (" in the air: the vehicle drops" if dropped else ""))
                self.client.disarm_start(force=True)
            if landed_since is not None and out.landed:
                if not disarm_sent and now - landed_since > b.disarm_after_landed_s:
                    disarm_sent = True
                    self.client.disarm_start()
            gone = self.vehicle_alive()
            if gone:
                out.lost = gone
                return
            if now > end or time.monotonic() > wall_end:
                return
            time.sleep(0.02)
