"""What a session flying beside others needs of them (``Fleet``): one stop, one start, and the separation.

`hil fly --session` (``hil.fly.multi``) flies one ``hil.session.session.Session`` per vehicle, each in a
process of its own, and gives each a member of its fleet. The session asks its member, at the points below, and
does nothing else differently:

- ``stop_reason`` in every check: another vehicle stopped early (failsafe, refusal, Ctrl-C), so this one
  lands too (one failsafe lands all);
- ``left`` when this session stops early, so the others hear it at once;
- ``settled`` after the settle phase, then ``start_wall`` until it gives the host time of the common start:
  no replay starts before every vehicle settled, and all start on the same tick (the session streams its
  start point meanwhile);
- ``separate`` on every setpoint before the guard: the point to fly instead when this one would come
  within the separation minimum of another vehicle (its last safe point), else the point itself;
- ``sent`` with every setpoint as the guard sent it, and ``position`` once: where this vehicle is (lab m).

A session without a fleet (``None``) flies alone, as `hil fly TRAJ` does.
"""

from __future__ import annotations

from typing import Callable, Protocol

from firmware_model.wire.frames import Vec3


class Fleet(Protocol):
    """One vehicle's view of the session's other vehicles (``hil.fly.multi.Member`` is one)."""

    def position(self, where: Callable[[], Vec3 | None]) -> None:
        """Register how to read this vehicle's latest measured position (lab m, z up; None: unknown)."""

    def stop_reason(self) -> str | None:
        """Return why this vehicle must come down because of another (one line), or None."""

    def left(self, reason: str) -> None:
        """Say this vehicle's session stopped early, for ``reason``."""

    def settled(self) -> None:
        """Say this vehicle hovers at its start point, ready to replay."""

    def start_wall(self) -> float | None:
        """Return the host monotonic time (s) at which every replay starts, or None while one is not settled."""

    def separate(self, point: Vec3) -> Vec3:
        """Return ``point``, or this vehicle's last safe point when ``point`` would come too close to another."""

    def sent(self, pos: Vec3, k: int | None = None) -> None:
        """Record the setpoint (lab m) this vehicle was just sent; ``k`` its replay index (None: not replaying)."""
