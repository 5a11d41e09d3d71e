"""Bringing a session's vehicle side up and watching it: the link, the children, their liveness, the signals.

The one session runner of `hil fly` (hil.fly.flight) and `hil live`
(hil.live.run): both open the host link before the emulator starts (so its
first heartbeat is not lost), start the children `--vehicle` needs, give the
session a check that says when one of them died, and turn SIGINT/SIGTERM into
a landing request for as long as the flight lasts.
"""

from __future__ import annotations

import shutil
import signal
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol

from firmware_model.wire.ready import BRIDGE_READY
from hil.fly.children import Child, bridge_argv, fly_children
from hil.vehicle.client import MavlinkClient
from trajectories.errors import FlightAborted, InputError

if TYPE_CHECKING:
    from types import FrameType

    from hil.session.landing import Interrupts
    from safety.profile import LabProfile

EMULATOR_READY_TIMEOUT_S = 120.0  # s: a cold numba cache compiles the flight stack first
BRIDGE_READY_TIMEOUT_S = 30.0  # s: a zenoh session and a config file


class VehicleSide(Protocol):
    """What the runner needs of a command's options (hil.fly.flight.FlyOptions is one)."""

    @property
    def url(self) -> str:
        """The pymavlink URL the host listens on or connects to."""

    @property
    def emulated(self) -> bool:
        """True when the session starts and stops the vehicle itself."""

    @property
    def instance(self) -> int:
        """The emulated instance (ports 14540+N)."""

    @property
    def mocap(self) -> Any:
        """firmware_model.options.MocapMode: zenoh starts a bridge."""

    @property
    def speed(self) -> float:
        """The emulator's speed-up."""

    @property
    def signing_key(self) -> str | None:
        """The MAVLink 2 signing key file, or None."""


class InterruptSignals:
    """SIGINT/SIGTERM -> ``interrupts.request`` for the duration of a flight, then the old handlers back."""

    def __init__(self, interrupts: Interrupts) -> None:
        self.interrupts = interrupts
        self.old: dict[int, Any] = {}

    def __enter__(self) -> "InterruptSignals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                self.old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread (tests calling fly() from a thread)
                pass
        return self

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.interrupts.request(signal.Signals(signum).name)

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self.old.items():
            signal.signal(sig, handler)


def open_link(opts: VehicleSide, out: Path, created: bool, key: bytes | None) -> MavlinkClient:
    """Return the host's MAVLink client, recording to out/session.tlog (the run directory removed if it fails)."""
    try:
        return MavlinkClient(opts.url, tlog_path=out / "session.tlog", signing_key=key)
    except (InputError, FlightAborted):  # a bad option, or a tcp: vehicle that is not there: nothing flew
        if created:
            shutil.rmtree(out, ignore_errors=True)
        raise


def start_children(opts: VehicleSide, profile: LabProfile, configs: dict[str, str], out: Path, children: list[Child],
                   say: Callable[[str], None], interrupted: Callable[[], bool]) -> None:
    """Start the vehicle-side processes ``opts.vehicle`` needs, appending each to ``children`` as it starts."""
    if not opts.emulated:
        return
    for child in fly_children(opts, configs.get("emulator")):
        ch = Child(child.name, child.argv, out / child.log_name, child.ready)
        children.append(ch)
        say(f"fly: started {child.name} (instance {opts.instance}, pid {ch.pid})")
        ch.wait_ready(EMULATOR_READY_TIMEOUT_S, interrupted)
    if opts.mocap == "zenoh":
        argv = bridge_argv(instance=opts.instance, zenoh_config=configs["bridge"], speed=opts.speed,
                           lost_after_s=profile.failsafe.mocap_timeout_s, signing_key=opts.signing_key)
        br = Child("the mocap bridge", argv, out / "bridge.log", BRIDGE_READY)
        children.append(br)
        say(f"fly: started the mocap bridge (pid {br.pid})")
        br.wait_ready(BRIDGE_READY_TIMEOUT_S, interrupted)


def alive_check(children: list[Child]) -> Callable[[], str | None]:
    """Return a function giving why a child died mid-flight (one line), or None while all run.

    The session gets two: the emulator's (gone: the vehicle is lost) and the helpers' (the bridge
    gone is lost mocap: the vehicle still answers and is landed).
    """
    def vehicle_alive() -> str | None:
        for ch in children:
            code = ch.exited()
            if code is not None:
                how = f"was killed by {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
                return f"{ch.name} {how} mid-flight (last output: {ch.last_error()})"
        return None

    return vehicle_alive
