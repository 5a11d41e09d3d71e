"""What a `hil fly` run shows while it flies: session.mcap, params.json, the live view, the setpoint key.

``FlyOutputs.open`` wires one hil.fly.tap.Tap to its sinks and the session's
sources (the MAVLink client both ways, the run writer, the mocap feed, the
session log); ``close`` ends them after the flight, whatever happened. Kept
out of hil.fly.flight so the flight's order of things stays readable there.
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from hil.fly.setpoint_pub import SetpointPublisher
from hil.fly.tap import PHASES, Tap
from hil.replay.plan import RunMode
from hil.rundir.directory import fence_record
from hil.rundir.mcap_log import SESSION_MCAP, McapLog
from hil.rundir.params import ParamReadback, emulator_defaults, gain_defaults, write_params
from hil.view.live import VIEW_LOG, LiveView
from hil.view.model import RESULT_TOPIC, result_doc
from trajectories.errors import InputError

if TYPE_CHECKING:
    import zenoh

    from hil.replay.plan import Plan
    from hil.rundir.directory import Metrics
    from hil.session.outcome import Outcome
    from hil.session.scheduler import SessionClock
    from hil.vehicle.client import MavlinkClient
    from safety.profile import LabProfile
    from trajectories.trajectory import Trajectory


class FlyOutputs:
    """The observers of one fly run; every method is safe to call on any exit path."""

    def __init__(self, tap: Tap, say: Callable[[str], None]) -> None:
        self.tap = tap
        self.say = say
        self.mcap: McapLog | None = None
        self.view: LiveView | None = None
        self.setpoints: SetpointPublisher | None = None
        self.params: ParamsBeforeArm | None = None
        self.clock: SessionClock | None = None  # the session clock once the session exists: events carry vehicle time
        self.phases: tuple[str, ...] = PHASES  # the session's phases, as its /session record lists them

    @classmethod
    def open(cls, out: Path, client: MavlinkClient, *, labels: dict[str, str], profile: LabProfile, plan: Plan,
             view_port: int | None, say: Callable[[str], None], emulated_instance: int | None,
             phases: tuple[str, ...] = PHASES) -> "FlyOutputs":
        """Start session.mcap (and the view when ``view_port`` is not None) and observe ``client``."""
        self = cls(Tap(), say)
        self.phases = phases
        self.params = ParamsBeforeArm(client, labels["controller"], emulated_instance, out)
        self.mcap = McapLog(out / SESSION_MCAP, metadata=labels)
        self.tap.add(self.mcap)
        if view_port is not None:
            self.view = LiveView(view_port, out / VIEW_LOG).start()  # a process of its own: pages cannot slow us
            self.tap.add(self.view)
            say(f"fly: live view at {self.view.url}")
        self.tap.session(trajectory=labels["trajectory"], controller=labels["controller"], mode=labels["mode"],
                         vehicle=labels["vehicle"], profile=profile, plan=plan, phases=phases)
        self.tap.attach(client)
        return self

    @classmethod
    def for_fly(cls, opts: Any, out: Path, created: bool, client: MavlinkClient, traj: Trajectory, profile: LabProfile,
                plan: Plan,
                say: Callable[[str], None]) -> "FlyOutputs":
        """Return the outputs of a `hil fly` run (hil.fly.flight.FlyOptions ``opts``); on a busy view port, clean up."""
        labels = {"trajectory": traj.id, "controller": str(opts.controller),
                  "mode": str(RunMode.of(opts.feedforward)),
                  "vehicle": "emulated" if opts.target.kind.value == "emulated" else opts.vehicle}
        try:
            return cls.open(out, client, labels=labels, profile=profile, plan=plan, view_port=opts.view_port,
                            say=say, emulated_instance=opts.instance if opts.emulated else None)
        except InputError:  # the view's port is taken: nothing was started, no run directory is left
            client.close()
            if created:
                shutil.rmtree(out, ignore_errors=True)
            raise

    def log(self, line: str) -> None:
        """Say ``line`` and record it as an event (phase, failsafe or log)."""
        self.say(line)
        body = line.split(": ", 1)[1] if ": " in line else line
        if body.startswith("live: "):  # `hil live`'s protocol phases: "fly: live: acquisition (reward) ..."
            body = body[len("live: "):]
        word = body.split(" ", 1)[0]

        kind = "phase" if word in self.phases else ("failsafe" if "failsafe" in body else "log")
        clock = self.clock
        self.tap.event(kind, line, clock.now() if clock is not None and clock.synced else None,
                       phase=word if kind == "phase" else None)

    def read_params(self) -> None:
        """Read the vehicle's parameters back (the session calls this after preflight, before arming)."""
        assert self.params is not None  # set by open()
        self.params.read()

    def publish_setpoints(self, zenoh_session: zenoh.Session, vehicle: str, configs: dict[str, str]) -> None:
        """Put every setpoint on kickflight/<vehicle>/setpoint, and tell the user how to watch the session."""
        endpoints = zenoh_endpoints(configs)
        self.setpoints = SetpointPublisher(zenoh_session, vehicle)
        self.tap.add(self.setpoints)
        self.say(f"fly: zenoh: {endpoints}; keys kickflight/{vehicle}/state (filtered mocap), "
                 f"{self.setpoints.key} (every setpoint), mocap/{vehicle}/pose (raw); "
                 f"watch with any zenoh client subscribed to 'kickflight/{vehicle}/**' (README: watching a session)")

    def close(self, outcome: Outcome | None) -> None:
        """Record how the run ended, close session.mcap and the setpoint key; the view serves until ``stop_view``."""
        if outcome is None:
            line = "fly: ended before the session started"
        else:
            line = "fly: completed" if outcome.completed else f"fly: ABORTED: {outcome.reason}"
        self.tap.event("end", line)
        if self.view is not None:  # the view stays fed until the run's result is in (``show_result``)
            self.tap.remove(self.view)
        self.tap.close()

    def show_result(self, metrics: Metrics) -> None:
        """Give the view the run's scores, as metrics.json has them (the page's result panel)."""
        if self.view is not None:
            self.view.record(RESULT_TOPIC, time.time_ns(), result_doc(metrics))

    def extra(self, metrics_extra: dict[str, Any], profile: LabProfile) -> dict[str, Any]:
        """Write params.json; return ``metrics_extra`` with the fence and any observer failure added."""
        assert self.params is not None  # set by open()
        self.params.write()
        out = {**metrics_extra, "fence": fence_record(profile)}
        if self.tap.errors:  # session.mcap, the view or the setpoint key failed mid-flight (the flight went on)
            out["observer_errors"] = dict(self.tap.errors)
        return out

    def write_check(self, out: Path, *errors: Callable[[], str | None]) -> Callable[[], str | None]:
        """Return a check giving why the run directory can no longer be written (session.mcap or ``errors``)."""
        def failed() -> str | None:
            for error in (lambda: self.mcap.error if self.mcap is not None else None, *errors):
                got = error()
                if got:
                    return f"cannot write the run directory {out} ({got})"
            return None

        return failed

    def stop_view(self, directory: Path) -> None:
        """Stop the view's server (the open pages keep their last picture)."""
        if self.view is not None:
            self.view.stop()
            lost = f" ({self.view.dropped} records did not reach it)" if self.view.dropped else ""
            if self.view.error:
                lost += f"; {self.view.error}"
            self.say(f"fly: live view stopped{lost}; `hil view {directory}` replays the session")


def zenoh_endpoints(configs: dict[str, str]) -> str:
    """Return how the host's zenoh session is reached, for the start-of-flight line."""
    if "host" not in configs:
        return "the host is a zenoh peer with the default config (multicast scouting finds it on the LAN)"

    text = Path(configs["host"]).read_text(encoding="utf-8")
    listen = re.findall(r"tcp/[0-9.]+:[0-9]+", text)
    return f"host listens on {listen[0]}" if listen else "host zenoh config " + configs["host"]


class ParamsBeforeArm:
    """Reads the vehicle's parameters before arming (the session's hook) and writes params.json after."""

    def __init__(self, client: MavlinkClient, controller: str, emulated_instance: int | None, out: Path) -> None:
        self.reader = ParamReadback(client)
        self.controller = controller
        self.instance = emulated_instance
        self.out = out
        self.got: dict[str, Any] | None = None

    def read(self) -> None:
        """List every parameter now (PARAM_REQUEST_LIST); called by the session after preflight, before arming."""
        self.got = self.reader.read_all()

    def write(self) -> None:
        """Write params.json: what was read, with the emulator's boot table as defaults where known."""
        if self.instance is not None:
            defaults = emulator_defaults(self.controller, 1 + self.instance)
        else:
            defaults = gain_defaults()  # a Crazyflie-PX4 names its gains as the emulator does
        if self.got is None:
            record = {"source": "not read: the flight ended before arming", "complete": False, "params": {},
                      "defaults": defaults}
        else:
            record = {"source": "vehicle: PARAM_REQUEST_LIST before arming", "complete": self.got["complete"],
                      "count": self.got["count"], "params": self.got["params"], "defaults": defaults}
        write_params(self.out, record)
