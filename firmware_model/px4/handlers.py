"""How the emulated vehicle answers each MAVLink message a client sends, as PX4 answers it.

Commands (COMMAND_LONG and COMMAND_INT) to another system or component are
ignored; every other one gets exactly one COMMAND_ACK. A client retrying a
command (same command and parameters from the same sender within
RETRY_WINDOW_S of wall time) gets the first answer again and nothing is done
twice; a refused command sent again with confirmation 0 is judged afresh. Parameters: PX4's PARAM protocol with bytewise
int encoding
(``params_px4``). Missions: PX4's mission protocol, mission types MISSION, FENCE and
RALLY (``firmware_model.px4.mission``, which the core owns).

SET_POSITION_TARGET_LOCAL_NED, as PX4's mavlink_receiver reads it:

- frame MAV_FRAME_LOCAL_NED (1), or MAV_FRAME_BODY_NED (8) which, per the
  MAVLink definition, is LOCAL_NED for positions and the yaw-rotated body
  frame (forward, right, down) for velocity and acceleration;
- type_mask: position, velocity, acceleration each all-given or
  all-ignored (velocity/acceleration are feedforward; velocity alone flies
  velocity control), yaw or yaw rate or neither;
- any other frame, the force bit, a partial vector or a non-finite used
  field: the setpoint is ignored and a STATUSTEXT warning says why (once
  every WARN_EVERY_S per reason);
- type_mask bit 12 (TYPEMASK_GOTO, kickflight's): a high-level goTo to the
  position, over the duration in the yaw_rate field (s, 0 < d <= GOTO_MAX_S);
  only a stack with a high-level commander (a Crazyflie behind `hil gateway`)
  flies it, any other ignores it with a warning. The geofence judges its goal
  as it judges a setpoint.
"""

from __future__ import annotations

import math
import os
import sys
import time
from typing import TYPE_CHECKING, Protocol

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4 import mission, orbit, reposition, telemetry  # noqa: E402
from firmware_model.px4.commander import OffboardSetpoint  # noqa: E402
from firmware_model.px4.params import decode, encode  # noqa: E402
from firmware_model.wire import frames, px4  # noqa: E402
from firmware_model.wire.mavlink import (  # noqa: E402
    FORCE_DISARM_MAGIC,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    TYPEMASK_ACC_BITS,
    TYPEMASK_FORCE_SET,
    TYPEMASK_GOTO,
    TYPEMASK_POS_BITS,
    TYPEMASK_VEL_BITS,
    TYPEMASK_YAW_IGNORE,
    TYPEMASK_YAW_RATE_IGNORE,
)
from firmware_model.wire.statustext import CHUNK_LEN, statustext_chunks  # noqa: E402

if TYPE_CHECKING:
    from firmware_model.px4.core import VehicleCore
    from firmware_model.px4.link import MavlinkLink
    from firmware_model.px4.telemetry import StreamSchedule


class Links(Protocol):
    """The links a handler answers on and their telemetry schedules (same order): the vehicle loop's."""

    links: list["MavlinkLink"]
    schedules: list["StreamSchedule"]

M = mavlink2
RETRY_WINDOW_S = 1.5  # s wall: MAVSDK and pymavlink clients retry after 0.5-1 s, up to 3 times
WARN_EVERY_S = 2.0  # s wall between repeats of one STATUSTEXT warning
MEMO_MAX = 256  # entries of the retry and warning memories before old ones are dropped
PARAMS_PER_TICK = 4  # PARAM_VALUEs per commander tick while listing (800/s at 200 Hz): a list never floods a link
_VISION_ESTIMATORS = (M.MAV_ESTIMATOR_TYPE_VISION, M.MAV_ESTIMATOR_TYPE_VIO, M.MAV_ESTIMATOR_TYPE_MOCAP)


# Per-axis bounds of a SET_POSITION_TARGET field, far beyond any multirotor: a value past them
# is a corrupt or hostile message, not a setpoint; the geofence then judges the positions that remain.
_SETPOINT_MAX = ((1e4,) * 3, (100.0,) * 3, (1000.0,) * 3)  # m, m/s, m/s^2
_SETPOINT_FIELDS = ("position", "velocity", "acceleration")
GOTO_MAX_S = 60.0  # s: a goTo's longest duration; beyond, a corrupt field (a video frame's goTo lasts 30-100 ms)


def _as_int(value: float, default: int = 0) -> int:
    """Return a float command parameter as an int; NaN (MAVLink's "unused") or inf give ``default``."""
    return int(value) if math.isfinite(value) and abs(value) < 2**31 else default


def _name(raw: object) -> str:
    s = raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)
    return s.split("\0", 1)[0]


class MessageHandler:
    """Answers client messages for one vehicle core, on its links."""

    def __init__(self, core: "VehicleCore", links: Links) -> None:
        self.v = core
        self.out = links
        # (sys, comp, cmd) -> (params, wall, result)
        self._last_cmd: dict[tuple[int, int, int], tuple[tuple, float, int]] = {}
        self._param_queue: list[tuple["MavlinkLink", int]] = []
        self._warned: dict[str, float] = {}
        self._text_id = 0  # id of the last chunked STATUSTEXT (1..65535, wrapping)
        self._last_vpe: tuple[float, tuple[float, float, float]] | None = None
        self.errors = 0  # exceptions raised by handlers (bugs), reported on stderr once per kind
        core.missions.say = self.statustext  # the mission protocol's refusals go out before its ACK
        self._reported: set[str] = set()

    # --- helpers ----------------------------------------------------------------------------
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        sysid = self.v.sysid
        if target_system not in (0, sysid):
            return False
        return target_component is None or target_component in (0, 1)

    def warn(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None:
        """Send a STATUSTEXT on every link (only to the asker while answering one), at most once per WARN_EVERY_S per
        text."""
        now = time.monotonic()
        if now - self._warned.get(text, -math.inf) < WARN_EVERY_S:
            return
        if len(self._warned) > MEMO_MAX:  # a flood of distinct texts (unknown names) must not grow memory
            self._warned = {k: w for k, w in self._warned.items() if now - w < WARN_EVERY_S}
        self._warned[text] = now
        self.statustext(severity, text)

    def statustext(self, severity: int, text: str) -> None:
        """Send ``text`` as STATUSTEXT on every link, in chunks (one id for all links) when it is longer than one."""
        if len(text.encode("utf-8", "replace")) > CHUNK_LEN:
            self._text_id = self._text_id % 0xFFFF + 1
        for chunk, text_id, seq in statustext_chunks(text, self._text_id):
            for link in self.out.links:
                link.mav.statustext_send(severity, chunk, text_id, seq)

    def tick(self, t: float) -> None:
        """Per commander tick: pace the parameter list, the mission protocol's own messages, the commander's."""
        for _ in range(min(PARAMS_PER_TICK, len(self._param_queue))):
            link, index = self._param_queue.pop(0)
            self._send_param(link, index)
        self.v.missions.tick(self.out.links, t, time.monotonic())
        self._say_commander()

    def _say_commander(self) -> None:
        """Send the commander's pending messages as STATUSTEXT."""
        cmd = self.v.commander
        while cmd.messages:
            severity, text = cmd.messages.pop(0)
            self.statustext(severity, text)

    # --- dispatch ---------------------------------------------------------------------------
    def handle(self, link: "MavlinkLink", msg: mavlink2.MAVLink_message) -> None:
        """Answer one received message."""
        fn = _DISPATCH.get(msg.get_msgId())
        if fn is None:
            return
        try:
            fn(self, link, msg)
        except Exception as exc:  # a bug of ours must not take the vehicle out of the air: report it, fly on
            self.errors += 1
            kind = f"{msg.get_type()}: {type(exc).__name__}"
            if kind not in self._reported:
                self._reported.add(kind)
                sys.stderr.write(f"emulate: internal error handling {kind}: {exc}\n")
            self.warn(f"internal error handling {msg.get_type()}", M.MAV_SEVERITY_ERROR)

    def _command(self, link: "MavlinkLink", msg, is_int: bool) -> None:
        if not self._for_us(msg.target_system, msg.target_component):
            return
        if is_int:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        key = (msg.get_srcSystem(), msg.get_srcComponent(), msg.command)
        now = time.monotonic()
        sig = tuple(("nan" if math.isnan(p) else p) for p in params)
        last = self._last_cmd.get(key)
        retry = last is not None and last[0] == sig and now - last[1] < RETRY_WINDOW_S
        # a refused command asked again with confirmation 0 is a new attempt (the state may have changed);
        # MAVSDK marks retransmissions with confirmation > 0; an accepted one is never done twice
        # a message request is answered every time, as PX4 (MAVSDK's info plugin asks again, waits 0.5 s)
        if retry and last is not None and msg.command not in _ANSWERED_EVERY_TIME and (
                last[2] == MAV_RESULT_ACCEPTED or getattr(msg, "confirmation", 0) > 0):
            result, after = last[2], None
        else:
            result, after = self._execute(msg.command, params, msg.frame if is_int else None)
            if len(self._last_cmd) > MEMO_MAX:  # spoofed senders must not grow memory
                self._last_cmd = {k: e for k, e in self._last_cmd.items() if now - e[1] < RETRY_WINDOW_S}
            self._last_cmd[key] = (sig, now, result)
        self._say_commander()  # the reason first, then the ACK: a client quoting it on a refusal has it already
        link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        if after is not None:
            after(link)

    def _execute(self, command: int, p: tuple, frame: int | None = None):
        """Return (MAV_RESULT, follow-up sender or None) for one command (``frame``: COMMAND_INT's, else None)."""
        v = self.v
        cmd = v.commander
        t = v.t
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return cmd.arm(t), None
            if p[0] == 0.0:  # MAVSDK sends NaN for the unused param2: no force then
                return cmd.disarm(force=_as_int(p[1]) == FORCE_DISARM_MAGIC), None
            return MAV_RESULT_DENIED, None
        if command == M.MAV_CMD_DO_SET_MODE:
            if not _as_int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                self.warn("Set mode: only PX4 custom modes are supported")
                return MAV_RESULT_DENIED, None
            mode = px4.Px4Mode.from_main_sub(_as_int(p[1]), _as_int(p[2]))
            if mode is None:
                self.warn(f"Set mode: mode {_as_int(p[1])}/{_as_int(p[2])} not available")
                return MAV_RESULT_DENIED, None
            return cmd.set_mode(mode, t), None
        if command == M.MAV_CMD_NAV_TAKEOFF:
            return cmd.takeoff(p[6]), None
        if command == M.MAV_CMD_NAV_LAND:
            return cmd.land(), None
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return cmd.set_mode(px4.Px4Mode.RTL, t), None
        if command == M.MAV_CMD_DO_REPOSITION:
            return reposition.execute(v, p, frame), None
        if command == M.MAV_CMD_DO_ORBIT:
            return orbit.execute(v, p, frame), None
        if command in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            msgid = _as_int(p[0], -1) if command == M.MAV_CMD_REQUEST_MESSAGE else M.MAVLINK_MSG_ID_AUTOPILOT_VERSION
            if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                return MAV_RESULT_ACCEPTED, lambda link: telemetry.send_autopilot_version(link.mav)
            if msgid in telemetry.STREAMED:
                return MAV_RESULT_ACCEPTED, lambda link: self._send_now(link, msgid)
            return MAV_RESULT_DENIED, None
        return MAV_RESULT_UNSUPPORTED, None

    def _send_now(self, link: "MavlinkLink", msgid: int) -> None:
        snap = self.v.snapshot()
        telemetry.send(link.mav, msgid, snap)

    # --- parameters -------------------------------------------------------------------------
    def _send_param(self, link: "MavlinkLink", index: int) -> None:
        p = self.v.params.by_index(index)
        if p is not None:
            link.mav.param_value_send(p.name.encode(), encode(p.value, p.param_type), p.param_type, len(self.v.params),
                                      index)

    def _param_request_list(self, link, msg) -> None:
        if not self._for_us(msg.target_system):
            return
        if any(entry[0] is link for entry in self._param_queue):
            return  # already listing on this link: a repeated request is not a second list
        self._param_queue.extend((link, i) for i in range(len(self.v.params)))

    def _param_request_read(self, link, msg) -> None:
        if not self._for_us(msg.target_system):
            return
        table = self.v.params
        if msg.param_index >= 0:
            if table.by_index(msg.param_index) is not None:
                self._send_param(link, msg.param_index)
            else:
                self._param_error(link, msg, "", M.MAV_PARAM_ERROR_DOES_NOT_EXIST, msg.param_index)
            return
        name = _name(msg.param_id)
        if name in table:
            self._send_param(link, table.index_of(name))
        else:
            self.warn(f"[pm] unknown param: {name}")
            self._param_error(link, msg, name, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _param_set(self, link, msg) -> None:
        if not self._for_us(msg.target_system):
            return
        table = self.v.params
        name = _name(msg.param_id)
        p = table.by_name(name)
        if p is None:
            self.warn(f"[pm] unknown param: {name}")
            self._param_error(link, msg, name, M.MAV_PARAM_ERROR_DOES_NOT_EXIST)  # PX4 mavlink_parameters.cpp
            return
        value = decode(msg.param_value, p.param_type)
        why = table.set(name, value, param_type=msg.param_type)  # PX4 refuses a write of the wrong type
        if why is not None:
            self.warn(f"{name}: {why}")
            if msg.param_type == p.param_type:  # a wrong type is answered by the PARAM_VALUE's own type
                self._param_error(link, msg, name, M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
        self._send_param(link, table.index_of(name))  # the value now in force, changed or not (PX4)

    def _param_error(self, link, msg, name: str, error: int, index: int = -1) -> None:
        """Answer a refused PARAM_SET/PARAM_REQUEST_READ with PARAM_ERROR, which MAVSDK (>= 3.11) reports as the
        error itself (DoesNotExist, ValueOutOfRange) instead of waiting into a timeout."""
        link.mav.param_error_send(msg.get_srcSystem(), msg.get_srcComponent(), name.encode(), index, error)

    # --- missions ---------------------------------------------------------------------------
    def _mission(self, link, msg) -> None:
        self.v.missions.handle(link, msg, time.monotonic())
        self._say_commander()  # a mission accepted in flight may have changed the mode: say why

    def _manual_control(self, link, msg) -> None:
        if msg.target == self.v.sysid:  # PX4 takes sticks only addressed to itself
            self.v.sticks.update(msg.x, msg.y, msg.z, msg.r, self.v.t)

    # --- time -------------------------------------------------------------------------------
    def _timesync(self, link, msg) -> None:
        if msg.tc1 == 0:  # a request; ours are answers
            link.mav.timesync_send(int(self.v.t * 1e9), msg.ts1)

    # --- setpoints and mocap ----------------------------------------------------------------
    def _setpoint(self, link, msg) -> None:
        if msg.target_system != self.v.sysid:
            return  # PX4 takes setpoints only addressed to itself
        mask = msg.type_mask
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self.warn(f"Offboard: frame {frame} unsupported, setpoint ignored")
            return
        if mask & TYPEMASK_FORCE_SET:
            self.warn("Offboard: force setpoints unsupported, ignored")
            return
        groups: list[tuple[float, float, float] | None] = []
        for bits, values in ((TYPEMASK_POS_BITS, (msg.x, msg.y, msg.z)), (TYPEMASK_VEL_BITS, (msg.vx, msg.vy, msg.vz)),
                             (TYPEMASK_ACC_BITS, (msg.afx, msg.afy, msg.afz))):
            ignored = mask & bits
            if ignored not in (0, bits):
                self.warn(f"Offboard: partial type_mask {mask} unsupported, ignored")
                return
            if ignored:
                groups.append(None)
            elif not all(math.isfinite(c) for c in values):
                self.warn("Offboard: non-finite setpoint field, ignored")
                return
            elif not all(abs(c) <= limit for c, limit in zip(values, _SETPOINT_MAX[len(groups)], strict=True)):
                self.warn(f"Offboard: {_SETPOINT_FIELDS[len(groups)]} beyond physical bounds, ignored")
                return
            else:
                groups.append(values)
        pos, vel, acc = groups
        goto_s = self._goto_duration(msg, pos, vel, acc) if mask & TYPEMASK_GOTO else None
        if mask & TYPEMASK_GOTO and goto_s is None:
            return
        if pos is None and vel is None:
            self.warn("Offboard: setpoint needs position or velocity, ignored")
            return
        if frame == M.MAV_FRAME_BODY_NED:
            est = self.v.stack.estimate()
            yaw = frames.euler_zyx(*frames.quat_zup_to_ned(*est.quat))[2]
            c, s = math.cos(yaw), math.sin(yaw)
            vel = None if vel is None else (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
            acc = None if acc is None else (c * acc[0] - s * acc[1], s * acc[0] + c * acc[1], acc[2])
        yaw_sp = None
        if not mask & TYPEMASK_YAW_IGNORE and math.isfinite(msg.yaw):
            yaw_sp = frames.yaw_ned_to_zup(msg.yaw)
        yaw_rate = None
        if yaw_sp is None and not mask & TYPEMASK_YAW_RATE_IGNORE and math.isfinite(msg.yaw_rate):
            yaw_rate = frames.yaw_rate_ned_to_zup(msg.yaw_rate)
        self.v.offboard_setpoint(OffboardSetpoint(  # the core checks it against the geofence first
            t=self.v.t,
            pos=None if pos is None else frames.ned_to_zup(*pos),
            vel=None if vel is None else frames.ned_to_zup(*vel),
            acc=None if acc is None else frames.ned_to_zup(*acc),
            yaw=yaw_sp, yaw_rate=None if goto_s is not None else yaw_rate, goto_s=goto_s))

    def _goto_duration(self, msg, pos, vel, acc) -> float | None:
        """Return a goTo setpoint's duration (s, its yaw_rate field), or None after warning why it is ignored."""
        if getattr(self.v.stack, "go_to", None) is None:
            self.warn("Offboard: goTo needs a Crazyflie, ignored")  # a high-level commander (hil gateway)
            return None
        if pos is None or vel is not None or acc is not None:
            self.warn("Offboard: goTo: position only, ignored")
            return None
        d = float(msg.yaw_rate)
        if not (math.isfinite(d) and 0.0 < d <= GOTO_MAX_S):
            self.warn(f"Offboard: goTo duration {d:g} s, ignored")  # yaw_rate field: (0, GOTO_MAX_S]
            return None
        return d

    def _odometry(self, link, msg) -> None:
        if not self.v.config.external_estimate or msg.estimator_type not in _VISION_ESTIMATORS:
            return
        if msg.frame_id not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_FRD):
            self.warn(f"ODOMETRY: frame_id {msg.frame_id} unsupported")
            return
        pos = (msg.x, msg.y, msg.z)
        vel = (msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(c) for c in pos):
            return
        if not all(math.isfinite(c) for c in vel):
            vel = self._differentiate(pos)
        elif msg.child_frame_id == M.MAV_FRAME_BODY_FRD:
            q = msg.q  # body FRD -> local NED
            vel = frames.quat_rotate(q, vel) if all(math.isfinite(c) for c in q) else self._differentiate(pos)
        self._last_vpe = (self.v.t, pos)
        self.v.stack.set_external_estimate(frames.ned_to_zup(*pos), frames.ned_to_zup(*vel))

    def _vision_position(self, link, msg) -> None:
        if not self.v.config.external_estimate:
            return
        pos = (msg.x, msg.y, msg.z)
        if not all(math.isfinite(c) for c in pos):
            return
        vel = self._differentiate(pos)
        self._last_vpe = (self.v.t, pos)
        self.v.stack.set_external_estimate(frames.ned_to_zup(*pos), frames.ned_to_zup(*vel))

    @property
    def vision_t(self) -> float | None:
        """Return the vehicle time (s) the newest external estimate (ODOMETRY, VISION_POSITION_ESTIMATE) arrived."""
        return None if self._last_vpe is None else self._last_vpe[0]

    def _differentiate(self, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        last = self._last_vpe
        t = self.v.t
        if last is None or not (0.0 < t - last[0] < 0.2):
            return (0.0, 0.0, 0.0)
        dt = t - last[0]
        return tuple((a - b) / dt for a, b in zip(pos, last[1], strict=True))  # type: ignore[return-value]

    def _command_message(self, link, msg) -> None:
        if msg.command in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL):
            self._interval(link, msg)
        else:
            self._command(link, msg, msg.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_INT)

    def _interval(self, link, msg) -> None:
        # per link, as PX4: the interval applies to the link the command came in on
        if not self._for_us(msg.target_system, msg.target_component):
            return
        sched = self.out.schedules[self.out.links.index(link)]
        msgid = _as_int(msg.param1, -1)
        if msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = sched.set_interval(msgid, msg.param2, self.v.t)
            link.mav.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        else:
            link.mav.command_ack_send(msg.command, MAV_RESULT_ACCEPTED, 0, 0, msg.get_srcSystem(),
                                      msg.get_srcComponent())
            link.mav.message_interval_send(msgid, sched.interval_us(msgid))


_ANSWERED_EVERY_TIME = (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)

_DISPATCH = {
    M.MAVLINK_MSG_ID_COMMAND_LONG: MessageHandler._command_message,
    M.MAVLINK_MSG_ID_COMMAND_INT: MessageHandler._command_message,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: MessageHandler._param_request_list,
    M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: MessageHandler._param_request_read,
    M.MAVLINK_MSG_ID_PARAM_SET: MessageHandler._param_set,
    **{msgid: MessageHandler._mission for msgid in mission.MESSAGE_IDS},
    M.MAVLINK_MSG_ID_TIMESYNC: MessageHandler._timesync,
    M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: MessageHandler._setpoint,
    M.MAVLINK_MSG_ID_ODOMETRY: MessageHandler._odometry,
    M.MAVLINK_MSG_ID_VISION_POSITION_ESTIMATE: MessageHandler._vision_position,
    M.MAVLINK_MSG_ID_MANUAL_CONTROL: MessageHandler._manual_control,
}
