"""How a flight session ends: its phase bounds (``Timeouts``), what it measured (``Outcome``), and ``Stop``.

``Stop`` is raised inside `hil.session.session.Session` to end the flying phases early;
its ``action`` says how `hil.session.landing.Landing` brings the vehicle down.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hil.session.landing import LandingBounds
from hil.session.scheduler import JitterStats
from safety.monitor import Trigger


@dataclass(frozen=True)
class Timeouts:
    """Bounds of each phase, in session (vehicle) seconds unless named wall."""

    heartbeat_wall_s: float = 15.0  # first vehicle heartbeat (host s)
    preflight_s: float = 10.0  # healthy + estimate valid
    arm_s: float = 10.0  # armed flag seen in the heartbeat: 1 Hz, so at 20 % loss 3 s missed it 0.8 % of the time
    takeoff_s: float = 20.0  # reach the start altitude
    takeoff_tol_m: float = 0.1  # m: altitude reached within this
    prestream_s: float | None = None  # stream setpoints this long before OFFBOARD; None: the dialect's
    offboard_confirm_s: float = 10.0  # heartbeat shows OFFBOARD: 1 Hz, so at 20 % loss 3 s missed it (as arm_s)
    settle_min_s: float = 2.0  # hover at the start point at least this long (as simulate_track settle_s)
    settle_max_s: float = 40.0  # and at most this long (mellinger's z integrator closes the last 2 mm in ~35 s)
    settle_tol_m: float = 0.002  # m: start point reached within this (a replay without bias)
    hold_s: float = 1.0  # hold the last point this long
    landing: LandingBounds = LandingBounds()  # land, disarm, failsafe hold


@dataclass
class Outcome:
    """How a session ended and what it measured."""

    completed: bool = False  # the whole trajectory was replayed and the vehicle landed
    reason: str | None = None  # why it stopped early (one line), None when completed
    failsafe: dict[str, Any] | None = None  # the monitor's latched trigger as metrics.json safety.failsafe
    triggers: list[dict[str, Any]] = field(default_factory=list)
    sent: int = 0  # trajectory setpoints sent
    send_times: list[float] = field(default_factory=list)  # session s of each trajectory setpoint send
    replay_boot_ms: list[int] = field(default_factory=list)  # time_boot_ms sent with each trajectory setpoint
    asked: list[tuple[float, float, float]] = field(default_factory=list)  # m, each one's position as the guard sent it
    jitter: JitterStats | None = None
    landed: bool = False
    disarmed: bool = False
    start_error_m: float | None = None  # m, distance from the start point when the replay began
    lost: str | None = None  # why the vehicle stopped answering, if it did (landing then unconfirmed)
    phase: str = "connect"  # the last phase entered
    armed_wall: float | None = None  # host s of the arm the vehicle confirmed (None: never armed, "not started")

    @property
    def armed(self) -> bool:
        """True once the vehicle was seen armed: the flight started."""
        return self.armed_wall is not None

    @property
    def setpoint_rate_hz(self) -> float | None:
        """Return trajectory setpoints per session second, from the send instants."""
        ts = self.send_times
        return (len(ts) - 1) / (ts[-1] - ts[0]) if len(ts) >= 2 and ts[-1] > ts[0] else None


class Stop(Exception):
    """Ends the flying phases early: ``action`` says how to bring the vehicle down."""

    def __init__(self, reason: str, action: str, trigger: Trigger | None = None,
                 failsafe: dict[str, Any] | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.action = action  # "land" | "hold" | "abort" | "none" (not airborne)
        self.trigger = trigger  # the runtime monitor's, when it decided
        self.failsafe = failsafe  # the vehicle's own failsafe, for metrics.json safety.failsafe
