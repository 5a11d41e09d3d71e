"""The fly session as `hil fly` runs it: hil.session.Session plus what the run directory and the user are owed.

- ``before_arm``: called after preflight, before arming (params.json reads
  the vehicle's parameters back there, so they are the ones it arms with);
- the arm the vehicle confirmed is stamped in ``Outcome.armed_wall`` (a run
  that never armed is "not started");
- a vehicle that disarms on its own after that (PX4's auto-disarm:
  COM_DISARM_PRFLT armed but never flown, COM_DISARM_LAND after a landing; or
  another ground station) ends the flight with what the vehicle said, instead
  of a later phase timing out without a reason.
"""

from __future__ import annotations

import time
from typing import Any, Callable

from hil.outcome import Stop
from hil.session import Session


class ObservedSession(Session):
    """Session with a before-arm hook and a disarm that is explained."""

    def __init__(self, *args: Any, before_arm: Callable[[], None] = lambda: None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.before_arm = before_arm

    def _arm(self) -> None:
        self.before_arm()
        since = time.monotonic()
        super()._arm()
        self.outcome.armed_wall = since

    def _check(self, *, flying: bool = True) -> None:
        if self.outcome.armed and not self.client.status().armed:
            said = self.client.statustexts_since(self.outcome.armed_wall)
            raise Stop("the vehicle disarmed on its own" + (f" (vehicle says: {said[-1]!r})" if said else ""), "none")
        super()._check(flying=flying)
