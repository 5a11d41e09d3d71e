"""What a fly session shows the outside world: one stream of typed records, fanned out to sinks.

A record is a topic name and a JSON-able dict (lab frame, z up, metres,
seconds). Every consumer -- ``session.mcap`` (``hil.rundir.mcap_log``), the live
view (``hil.view``), the zenoh setpoint key (``hil.fly.setpoint_pub``) -- sees
the same records in the same order, so what the view shows live is exactly
what ``hil view DIR`` replays from session.mcap.

Sources, each observed without the session knowing:

- the MAVLink client, both ways (``attach``): every setpoint sent
  (SET_POSITION_TARGET_LOCAL_NED, back in the lab frame), and the vehicle's
  position, attitude, mode/armed, sensor health, landed state and texts;
- the mocap feed (``tee``: the bridge's filtered state);
- the run writer (``wrap_writer``): each flight.csv row, stamped with the
  session time of the setpoint it follows;
- the session log (``event``): phases, failsafes, how it ended.

Times: ``t`` is the vehicle's clock (time_boot_ms / 1000, the session clock)
where the message carries one; the record's host time (ns since the Unix
epoch) is the MCAP log time.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Protocol, Sequence, cast

from firmware_model.wire import frames, mavlink
from hil.vehicle.dialect import dialect_for

if TYPE_CHECKING:
    from firmware_model.wire.mavlink import MavMessage
    from hil.fly.telemetry import TelemetryWriter
    from hil.replay.plan import Plan
    from hil.rundir.directory import RunWriter
    from hil.vehicle.client import MavlinkClient
    from hil.vehicle.interface import VehicleStatus
    from safety.profile import LabProfile


class Sink(Protocol):
    """A consumer of records."""

    def record(self, topic: str, wall_ns: int, doc: dict[str, Any]) -> None:
        """Take one record (called from the MAVLink receive thread, the mocap thread or the main thread)."""

    def close(self) -> None:
        """Flush and release."""


def _v(xyz: Sequence[float]) -> list[float]:
    return [round(float(c), 6) for c in xyz]


class Tap:
    """Fans records out to ``sinks``; one failing sink is remembered and skipped, never breaks the flight."""

    def __init__(self, sinks: Sequence[Sink] = ()) -> None:
        self.sinks = list(sinks)
        self.errors: dict[str, str] = {}  # sink class -> first failure
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self._last_setpoint_t: float | None = None

    def add(self, sink: Sink) -> None:
        """Add one more sink (records from now on)."""
        self.sinks.append(sink)

    def remove(self, sink: Sink) -> None:
        """Stop sending records to ``sink`` (it is not closed here)."""
        with self._lock:
            self.sinks.remove(sink)

    def emit(self, topic: str, doc: dict[str, Any], wall_ns: int | None = None) -> None:
        """Send one record to every sink, in order, under one lock (so all sinks see one order)."""
        wall_ns = time.time_ns() if wall_ns is None else wall_ns
        with self._lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1
            for sink in self.sinks:
                name = type(sink).__name__
                if name in self.errors:
                    continue
                try:
                    sink.record(topic, wall_ns, doc)
                except Exception as exc:  # disk full, a closed zenoh session: keep flying, report it
                    self.errors[name] = f"{type(exc).__name__}: {exc}"

    def event(self, kind: str, text: str, t: float | None = None, phase: str | None = None) -> None:
        """Record a session event (phase entered, failsafe, the end); ``phase``: the name of the phase entered."""
        self.emit("/events", {"t": None if t is None else round(t, 4), "kind": kind, "text": text, "phase": phase})

    def session(self, *, trajectory: str, controller: str, mode: str, vehicle: str, profile: LabProfile,
                plan: Plan, phases: Sequence[str] = ()) -> None:
        """Record what the session flies: its labels, the lab fence, the placed reference path and its phases
        (``PHASES`` unless given: `hil live` names its protocol's phases in place of the replay)."""
        f = profile.fence
        ref = [[round(float(t), 4), *_v(p)] for t, p in zip(plan.t, plan.ref, strict=True)]
        self.emit("/session", {"trajectory": trajectory, "controller": controller, "mode": mode, "vehicle": vehicle,
                               "fence": {"min": _v(f.min), "max": _v(f.max), "margin": float(f.margin)},
                               "reference": ref, "phases": list(phases or PHASES)})

    def close(self) -> None:
        """Close every sink (each once, even if one fails)."""
        for sink in self.sinks:
            try:
                sink.close()
            except Exception as exc:
                self.errors.setdefault(type(sink).__name__, f"{type(exc).__name__}: {exc}")

    # -- MAVLink, both ways --------------------------------------------------------------------
    def attach(self, client: MavlinkClient) -> None:
        """Observe ``client`` (hil.vehicle.client.MavlinkClient): received messages and sent setpoints."""
        client.add_listener(self._on_received)
        client.add_send_listener(self._on_sent)

    def _on_sent(self, msg: MavMessage) -> None:
        if msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return
        t = msg.time_boot_ms / 1000.0
        doc: dict[str, Any] = {"t": t, "pos": _v(frames.ned_to_zup(msg.x, msg.y, msg.z)), "vel": None, "acc": None,
                               "yaw": round(frames.yaw_ned_to_zup(msg.yaw), 6)}
        if msg.type_mask == mavlink.TYPEMASK_POSITION_VELOCITY_ACCEL:
            doc["vel"] = _v(frames.ned_to_zup(msg.vx, msg.vy, msg.vz))
            doc["acc"] = _v(frames.ned_to_zup(msg.afx, msg.afy, msg.afz))
        self._last_setpoint_t = t
        self.emit("/setpoint", doc)

    def _on_received(self, msg: MavMessage, wall: float) -> None:
        handler = _RECEIVED.get(msg.get_type())
        if handler is not None:
            topic, doc = handler(msg)
            if doc is not None:
                self.emit(topic, doc)

    # -- other sources ---------------------------------------------------------------------------
    def tee(self, telemetry: TelemetryWriter | None) -> TelemetryWriter:
        """Return a telemetry.csv writer stand-in that also records the mocap samples it is given."""
        return cast("TelemetryWriter", _TelemetryTee(telemetry, self))  # it has the writer's vehicle() and mocap()

    def wrap_writer(self, writer: RunWriter) -> RunWriter:
        """Return ``writer`` whose ``add`` also records a /flight row (every other attribute is the writer's)."""
        return cast("RunWriter", _WriterTap(writer, self))


# the session's phases in their order (hil.session: connect..hold; hil.session.landing: land, landed, disarmed)
PHASES = ("connect", "preflight", "arm", "takeoff", "offboard", "settle", "replay", "hold", "land", "landed",
          "disarmed")


def _heartbeat(msg: MavMessage) -> tuple[str, dict[str, Any] | None]:
    if msg.get_srcComponent() != mavlink.AUTOPILOT_COMPID or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
        return "/vehicle/heartbeat", None  # a GCS or a companion, not the vehicle
    d = dialect_for(msg.autopilot)
    cm = int(msg.custom_mode)
    return "/vehicle/heartbeat", {"mode": d.mode_name(cm) if d is not None else str(cm),
                                  "armed": bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                                  "system_status": int(msg.system_status)}


def _statustext(msg: MavMessage) -> tuple[str, dict[str, Any]]:
    text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode("utf-8", "replace")
    return "/vehicle/statustext", {"severity": int(msg.severity), "text": text.rstrip("\x00")}


def _sys_status(msg: MavMessage) -> tuple[str, dict[str, Any]]:
    mv, pct = int(msg.voltage_battery), int(msg.battery_remaining)
    return "/vehicle/sys_status", {
        "present": int(msg.onboard_control_sensors_present), "enabled": int(msg.onboard_control_sensors_enabled),
        "health": int(msg.onboard_control_sensors_health),
        "vision_ok": bool(msg.onboard_control_sensors_health & mavlink.SENSOR_VISION_POSITION),
        "battery_v": None if mv == mavlink.BATTERY_VOLTAGE_UNKNOWN else mv / 1000.0,  # V
        "battery_remaining": None if pct == mavlink.BATTERY_REMAINING_UNKNOWN else pct}  # %


_RECEIVED: dict[str, Callable[[Any], tuple[str, dict[str, Any] | None]]] = {
    "LOCAL_POSITION_NED": lambda m: ("/vehicle/local_position", {
        "t": m.time_boot_ms / 1000.0, "pos": _v(frames.ned_to_zup(m.x, m.y, m.z)),
        "vel": _v(frames.ned_to_zup(m.vx, m.vy, m.vz))}),
    "ATTITUDE_QUATERNION": lambda m: ("/vehicle/attitude", {
        "t": m.time_boot_ms / 1000.0, "q": _v(frames.quat_ned_to_zup(m.q1, m.q2, m.q3, m.q4))}),
    "HEARTBEAT": _heartbeat,
    "SYS_STATUS": _sys_status,
    "EXTENDED_SYS_STATE": lambda m: ("/vehicle/landed_state", {"landed_state": int(m.landed_state)}),
    "STATUSTEXT": _statustext,
}


class _TelemetryTee:
    def __init__(self, telemetry: TelemetryWriter | None, tap: Tap) -> None:
        self._telemetry, self._tap = telemetry, tap

    def vehicle(self, wall: float, status: VehicleStatus) -> None:
        if self._telemetry is not None:
            self._telemetry.vehicle(wall, status)

    def mocap(self, wall: float, t_source: float, pos: Sequence[float], vel: Sequence[float] | None) -> None:
        if self._telemetry is not None:
            self._telemetry.mocap(wall, t_source, pos, vel)
        self._tap.emit("/mocap/state", {"t": round(float(t_source), 6), "pos": _v(pos),
                                        "vel": None if vel is None else _v(vel)})


class _WriterTap:
    def __init__(self, writer: RunWriter, tap: Tap) -> None:
        self._writer, self._tap = writer, tap

    def __getattr__(self, name: str) -> Any:
        return getattr(self._writer, name)

    def add(self, t: float, ref_xyz: Sequence[float], meas_xyz: Sequence[float]) -> None:
        self._writer.add(t, ref_xyz, meas_xyz)
        self._tap.emit("/flight", {"t": round(float(t), 6), "t_session": self._tap._last_setpoint_t,
                                   "ref": _v(ref_xyz), "meas": _v(meas_xyz)})
