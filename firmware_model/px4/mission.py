"""PX4's MAVLink mission protocol for the emulated vehicle: upload, download, clear, set current, progress.

Socket-free: ``MissionManager.handle(link, msg, wall)`` answers one client
message on ``link`` (anything with a pymavlink ``mav``), ``tick(links, t,
wall)`` sends what PX4's mission manager sends on its own. Wall time paces
the transfer (its retries and time-out, against the client's own, which run
in wall time too); vehicle time paces the progress stream.

As PX4's MavlinkMissionManager (src/modules/mavlink/mavlink_mission.cpp):

- mission types MISSION (0), FENCE (1) and RALLY (2), each stored apart, at
  most 10000 / 64 / 32 items (PX4 SITL's CONFIG_NUM_MISSION_ITMES_SUPPORTED,
  dataman.h DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX); more:
  MAV_MISSION_NO_SPACE;
- upload: MISSION_COUNT -> MISSION_REQUEST_INT (or MISSION_REQUEST when the
  client speaks float items) per item -> MISSION_ACK; a request not answered
  within RETRY_TIMEOUT_S is sent again, a transfer silent for
  PROTOCOL_TIMEOUT_S is dropped ("operation timeout"); COUNT 0 clears; a
  transfer only replaces the stored list once it is complete and accepted;
- download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT ->
  MISSION_ITEM_INT (the items as uploaded) ... -> MISSION_ACK;
- MISSION_CLEAR_ALL (a type or ALL) -> MISSION_ACK ACCEPTED;
- MISSION_SET_CURRENT: the item flown next, answered with MISSION_CURRENT;
- item codes: a frame other than global or MISSION ->
  MAV_MISSION_UNSUPPORTED_FRAME, a command PX4 does not take ->
  MAV_MISSION_UNSUPPORTED, a fence or rally item in a mission or a polygon
  of fewer than 3 vertices -> MAV_MISSION_ERROR, another partner while busy
  -> MAV_MISSION_ERROR;
- MISSION_CURRENT once a second and when the current item changes (seq,
  total, mission_state); MISSION_ITEM_REACHED when an item is reached, then
  again once a second, 10 times.

Safety, where this vehicle is stricter than PX4 (which accepts any mission
and lets its navigator refuse to fly it later): a mission with an item or a
leg outside the vehicle's geofence is refused at upload with
MAV_MISSION_ERROR (PX4's code for an item that fails its checks) and a
STATUSTEXT naming the item; an uploaded fence whose inclusion zones reach
beyond the profile's envelope is refused the same way (a user's fence may
only shrink the lab's). An accepted fence applies at once
(``firmware_model.px4.geofence``), and the stored mission is checked again.
"""

from __future__ import annotations

import os
import zlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4.geo import project  # noqa: E402
from firmware_model.px4.geofence import FenceZone  # noqa: E402
from firmware_model.px4.mission_flight import (  # noqa: E402
    GLOBAL_FRAMES,
    MISSION_FRAME,
    MISSION_FRAME_COMMANDS,
    POSITION_COMMANDS,
    MissionFlight,
    compile_step,
    path_breach,
)
from firmware_model.wire import frames  # noqa: E402

if TYPE_CHECKING:
    from firmware_model.px4.commander import Commander
    from firmware_model.px4.geo import GeoOrigin
    from firmware_model.px4.geofence import VehicleFence

M = mavlink2
MISSION, FENCE, RALLY, ALL = 0, 1, 2, 255  # MAV_MISSION_TYPE
MAX_COUNT = {MISSION: 10000, FENCE: 64, RALLY: 32}
PROTOCOL_TIMEOUT_S = 5.0  # s wall, MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
RETRY_TIMEOUT_S = 0.5  # s wall, MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
CURRENT_EVERY_S = 1.0  # s vehicle time between MISSION_CURRENT (PX4's _slow_rate_limiter, 1 Hz)
REACHED_REPEATS = 10  # MISSION_ITEM_REACHED sent again this many times, once per CURRENT_EVERY_S
FENCE_POLYGONS = {5001: True, 5002: False}  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION
FENCE_CIRCLES = {5003: True, 5004: False}  # MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION
FENCE_RETURN_POINT, RALLY_POINT = 5000, 5100
IDLE, SENDLIST, GETLIST = "idle", "sendlist", "getlist"  # MAVLINK_WPM_STATE


@dataclass(frozen=True)
class Item:
    """One stored mission item, as MISSION_ITEM_INT carries it (lat/lon in degE7 for a global frame)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]
    x: float  # degE7 latitude (global frames) or param5
    y: float  # degE7 longitude (global frames) or param6
    z: float  # m altitude (global frames) or param7
    mission_type: int


def item_of(msg: Any) -> Item:
    """Return the ``Item`` of a MISSION_ITEM_INT or (float) MISSION_ITEM message."""
    x, y = float(msg.x), float(msg.y)
    if msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ITEM and msg.frame in GLOBAL_FRAMES:
        x, y = float(round(x * 1e7)), float(round(y * 1e7))  # PX4 stores lat/lon, sends them back as degE7
    return Item(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                (msg.param1, msg.param2, msg.param3, msg.param4), x, y, msg.z, msg.mission_type)


def check_item(item: Item, mission_type: int) -> tuple[int, str] | None:
    """Return (MAV_MISSION_RESULT, why) when PX4 refuses ``item`` in a list of ``mission_type``, or None."""
    cmd = item.command
    if item.frame not in GLOBAL_FRAMES and item.frame != MISSION_FRAME:
        return M.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} is not supported"
    fence_cmd = cmd in FENCE_POLYGONS or cmd in FENCE_CIRCLES or cmd in (FENCE_RETURN_POINT, RALLY_POINT)
    if mission_type == MISSION:
        if fence_cmd:
            return M.MAV_MISSION_ERROR, f"command {cmd} is a fence or rally item"
        known = POSITION_COMMANDS if item.frame in GLOBAL_FRAMES else MISSION_FRAME_COMMANDS
        if cmd not in known:
            return M.MAV_MISSION_UNSUPPORTED, f"command {cmd} is not supported in frame {item.frame}"
    elif mission_type == FENCE:
        if not fence_cmd or cmd == RALLY_POINT or item.frame not in GLOBAL_FRAMES:
            return M.MAV_MISSION_UNSUPPORTED, f"command {cmd} is not a fence item"
        if cmd in FENCE_POLYGONS and int(item.params[0] + 0.5) < 3:
            return M.MAV_MISSION_ERROR, "a fence polygon needs at least 3 vertices"
    elif cmd != RALLY_POINT or item.frame not in GLOBAL_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED, f"command {cmd} is not a rally point"
    return None


def _crc(items: list[Item]) -> int:
    """Return the list's opaque id (a CRC32 of its items; 0 for none), as PX4 identifies a stored list."""
    return zlib.crc32(repr(items).encode()) if items else 0


class MissionManager:
    """The mission protocol of one vehicle core: its stored lists, the transfer in progress, the progress stream."""

    def __init__(self, sysid: int, commander: "Commander", fence: "VehicleFence", param: Callable[[str], float],
                 geo: "GeoOrigin") -> None:
        self.sysid = sysid
        self.commander = commander
        self.fence = fence
        self.geo = geo
        self.flight = MissionFlight(commander, fence, param)
        self.stored: dict[int, list[Item]] = {MISSION: [], FENCE: [], RALLY: []}
        self.say: Callable[[int, str], None] = lambda severity, text: commander.messages.append((severity, text))
        self.state = IDLE
        self._type = MISSION
        self._partner: tuple[int, int] = (0, 0)
        self._link: Any = None
        self._int_on: dict[int, bool] = {}  # per link: its client speaks MISSION_ITEM_INT (PX4's _int_mode, per link)
        self._seq = 0  # the next item of the transfer
        self._count = 0
        self._rx: list[Item] = []
        self._current_in_upload = 0
        self._last_recv = 0.0  # wall
        self._last_sent = 0.0  # wall
        self._next_current = 0.0  # vehicle time of the next periodic MISSION_CURRENT
        self._sent_current = -1
        self._sent_reached = -1
        self._reached_repeats = 0

    # --- dispatch ---------------------------------------------------------------------------
    def handle(self, link: Any, msg: Any, wall: float) -> None:
        """Answer one mission message from a client (addressed to this vehicle's autopilot or anyone)."""
        # PX4's CHECK_SYSID_COMPID_MISSION: our system, and the autopilot, the mission planner or all components
        if msg.target_system != self.sysid or msg.target_component not in (0, 1, M.MAV_COMP_ID_MISSIONPLANNER):
            return
        kind = msg.get_msgId()
        fn = _HANDLERS.get(kind)
        if fn is not None:
            fn(self, link, msg, wall)

    def _ack(self, link: Any, to: tuple[int, int], result: int, mission_type: int | None = None) -> None:
        link.mav.mission_ack_send(to[0], to[1], result, self._type if mission_type is None else mission_type)

    def _from_partner(self, msg: Any) -> bool:
        return _src(msg) == self._partner

    # --- upload -----------------------------------------------------------------------------
    def _count_msg(self, link: Any, msg: Any, wall: float) -> None:
        mtype = msg.mission_type
        if self.state == GETLIST and self._from_partner(msg) and self._seq == 0:
            self._last_recv = wall
            self._request(wall)  # our first request was lost: ask again
            return
        if self.state != IDLE:
            self.say(M.MAV_SEVERITY_CRITICAL, "Mission upload refused: a transfer is in progress")
            self._ack(link, _src(msg), M.MAV_MISSION_ERROR, mtype)
            return
        if mtype not in self.stored:
            self._ack(link, _src(msg), M.MAV_MISSION_INVALID, mtype)
            return
        if msg.count > MAX_COUNT[mtype]:
            self._ack(link, _src(msg), M.MAV_MISSION_NO_SPACE, mtype)
            return
        self._type = mtype
        if msg.count == 0:
            self._commit([], link, _src(msg))
            return
        self.state, self._link, self._last_recv = GETLIST, link, wall
        self._partner = _src(msg)
        self._seq, self._count, self._rx, self._current_in_upload = 0, msg.count, [], 0
        self._request(wall)

    def _request(self, wall: float) -> None:
        self._last_sent = wall
        sysid, compid = self._partner
        if self._int_on.get(id(self._link), True):
            self._link.mav.mission_request_int_send(sysid, compid, self._seq, self._type)
        else:
            self._link.mav.mission_request_send(sysid, compid, self._seq, self._type)

    def _item_msg(self, link: Any, msg: Any, wall: float) -> None:
        self._int_on[id(link)] = msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_ITEM_INT
        if self.state != GETLIST or not self._from_partner(msg):
            if self.state == IDLE and self._from_partner(msg) and msg.seq + 1 == self._seq:
                self._ack(link, _src(msg), M.MAV_MISSION_ACCEPTED)  # our ACK was lost: the client sent the last again
            elif self.state == IDLE:
                self._ack(link, _src(msg), M.MAV_MISSION_ERROR)
            return
        if msg.mission_type != self._type:
            self._ack(link, _src(msg), M.MAV_MISSION_ERROR)
            return
        self._last_recv = wall
        if msg.seq != self._seq:
            return  # not the one asked for: ignored (PX4), the request is repeated
        item = item_of(msg)
        wrong = check_item(item, self._type)
        if wrong is not None:
            self._refuse(link, wrong[0], f"item {item.seq}: {wrong[1]}")
            return
        self._rx.append(item)
        if item.current:
            self._current_in_upload = item.seq
        self._seq += 1
        if self._seq < self._count:
            self._request(wall)
            return
        self.state = IDLE
        why = self._check_list(self._rx)
        if why is not None:
            self._refuse(link, M.MAV_MISSION_ERROR, why)
            return
        self._commit(self._rx, link, self._partner)

    def _refuse(self, link: Any, result: int, why: str) -> None:
        kind = {MISSION: "Mission", FENCE: "Geofence", RALLY: "Rally points"}[self._type]
        self.state = IDLE
        self.say(M.MAV_SEVERITY_CRITICAL, f"{kind} refused: {why}")
        self._ack(link, self._partner, result)

    def _check_list(self, items: list[Item]) -> str | None:
        """Return why a complete list cannot be taken (outside the fence, a fence that widens), or None."""
        if self._type == MISSION:
            steps = self._steps(items)
            return path_breach(self.fence, self.commander.estimate.pos, steps, self.commander.home)
        if self._type == FENCE:
            zones, why = self._zones(items)
            if why is not None:
                return why
            for i, zone in enumerate(zones):
                wide = self.fence.widens(zone)
                if wide is not None:
                    return f"zone {i} would widen the lab's fence: {wide}"
        return None

    def _steps(self, items: list[Item]):
        geo, home = self.geo, self.commander.home
        return [compile_step(item, geo, home) for item in items]

    def _zones(self, items: list[Item]) -> tuple[list[FenceZone], str | None]:
        """Return the fence zones of a FENCE list (lab frame), or why the list is not one."""
        geo = self.geo
        zones: list[FenceZone] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in FENCE_CIRCLES:
                zones.append(FenceZone(FENCE_CIRCLES[it.command], center=_lab_xy(geo, it), radius=it.params[0]))
                i += 1
            elif it.command in FENCE_POLYGONS:
                n = int(it.params[0] + 0.5)
                group = items[i:i + n]
                if len(group) < n or any(g.command != it.command for g in group):
                    return zones, f"item {it.seq}: polygon of {n} vertices is not followed by {n - 1} more"
                zones.append(FenceZone(FENCE_POLYGONS[it.command], vertices=tuple(_lab_xy(geo, g) for g in group)))
                i += n
            else:
                i += 1  # a return point: stored, not a zone
        return zones, None

    def _commit(self, items: list[Item], link: Any, partner: tuple[int, int]) -> None:
        """Store a complete, accepted list and put it in force; ACK it."""
        self.stored[self._type] = list(items)
        if self._type == MISSION:
            self.flight.load(self._steps(items), self._current_in_upload if items else 0)
            self._sent_current, self._sent_reached = -1, -1
        elif self._type == FENCE:
            self.fence.zones = tuple(self._zones(items)[0])
            self.flight.revalidate()
        self.state = IDLE
        self._ack(link, partner, M.MAV_MISSION_ACCEPTED)

    # --- download ---------------------------------------------------------------------------
    def _request_list(self, link: Any, msg: Any, wall: float) -> None:
        if self.state == SENDLIST and self._seq >= self._count:
            self.state = IDLE  # all sent, the client's ACK lost: a new list may start
        if not (self.state == IDLE or (self.state == SENDLIST and self._from_partner(msg)
                                       and msg.mission_type == self._type)):
            self.say(M.MAV_SEVERITY_INFO, "Mission download refused: a transfer is in progress")
            return
        if msg.mission_type not in self.stored:
            self._ack(link, _src(msg), M.MAV_MISSION_INVALID, msg.mission_type)
            return
        self._type = msg.mission_type
        self.state, self._link, self._last_recv = SENDLIST, link, wall
        self._partner = _src(msg)
        self._seq, self._count = 0, len(self.stored[self._type])
        link.mav.mission_count_send(*self._partner, self._count, self._type)
        if self._count == 0:
            self.state = IDLE

    def _request_msg(self, link: Any, msg: Any, wall: float) -> None:
        self._int_on[id(link)] = msg.get_msgId() == M.MAVLINK_MSG_ID_MISSION_REQUEST_INT
        if self.state != SENDLIST or not self._from_partner(msg) or msg.mission_type != self._type:
            return  # no transfer: ignored, as PX4 (some clients ask out of turn)
        self._last_recv = wall
        if msg.seq == self._seq and self._seq < self._count:
            self._seq += 1
        elif msg.seq != self._seq - 1:
            self.state = IDLE
            self.say(M.MAV_SEVERITY_CRITICAL, f"Mission download: item {msg.seq} requested out of turn")
            self._ack(link, _src(msg), M.MAV_MISSION_ERROR)
            return
        self._send_item(link, self.stored[self._type][msg.seq])

    def _send_item(self, link: Any, it: Item) -> None:
        sysid, compid = self._partner
        current = int(self._type == MISSION and it.seq == self.flight.current)
        if self._int_on.get(id(link), True):
            frame = {0: 5, 3: 6}.get(it.frame, it.frame)  # PX4 answers in the frame of the message kind
            link.mav.mission_item_int_send(sysid, compid, it.seq, frame, it.command, current, it.autocontinue,
                                           *it.params, int(it.x), int(it.y), it.z, it.mission_type)
        else:
            frame = {5: 0, 6: 3}.get(it.frame, it.frame)
            x, y = (it.x * 1e-7, it.y * 1e-7) if it.frame in GLOBAL_FRAMES else (it.x, it.y)
            link.mav.mission_item_send(sysid, compid, it.seq, frame, it.command, current, it.autocontinue,
                                       *it.params, x, y, it.z, it.mission_type)

    def _ack_msg(self, link: Any, msg: Any, wall: float) -> None:
        if self.state == SENDLIST and self._from_partner(msg) and msg.mission_type == self._type:
            self.state = IDLE  # the download is over (accepted, cancelled or failed: idle either way)
        elif self.state == GETLIST and self._from_partner(msg) and msg.type == M.MAV_MISSION_OPERATION_CANCELLED:
            self.state = IDLE
        elif self.state == GETLIST and self._from_partner(msg) and msg.type == M.MAV_MISSION_UNSUPPORTED:
            key = id(self._link)  # the client does not take this kind of request: ask with the other (PX4)
            self._int_on[key] = not self._int_on.get(key, True)
            self._request(wall)

    # --- clear, set current -----------------------------------------------------------------
    def _clear_msg(self, link: Any, msg: Any, wall: float) -> None:
        if self.state != IDLE:
            self.say(M.MAV_SEVERITY_CRITICAL, "Mission clear refused: a transfer is in progress")
            return
        kinds = (MISSION, FENCE, RALLY) if msg.mission_type == ALL else (msg.mission_type,)
        if not all(k in self.stored for k in kinds):
            self._ack(link, _src(msg), M.MAV_MISSION_INVALID, msg.mission_type)
            return
        for k in kinds:
            self._type = k
            self._current_in_upload = 0
            self._commit_quiet(k)
        self._ack(link, _src(msg), M.MAV_MISSION_ACCEPTED, msg.mission_type)

    def _commit_quiet(self, kind: int) -> None:
        self.stored[kind] = []
        if kind == MISSION:
            self.flight.load([])
        elif kind == FENCE:
            self.fence.zones = ()
            self.flight.revalidate()

    def _set_current_msg(self, link: Any, msg: Any, wall: float) -> None:
        if self.state != IDLE:
            self.say(M.MAV_SEVERITY_CRITICAL, "Mission set current refused: a transfer is in progress")
        elif msg.seq < len(self.stored[MISSION]):
            self.flight.set_current(msg.seq)
            self._send_current(self.commander.now, [link])
        else:
            self.say(M.MAV_SEVERITY_CRITICAL, f"Mission set current refused: item {msg.seq} is not in the mission")

    # --- what the vehicle sends on its own --------------------------------------------------
    def tick(self, links: list[Any], t: float, wall: float) -> None:
        """Per commander tick: repeat a lost request, drop a dead transfer, send MISSION_CURRENT/ITEM_REACHED."""
        if self.state == GETLIST and wall - self._last_sent > RETRY_TIMEOUT_S:
            self._request(wall)
        if self.state != IDLE and wall - self._last_recv > PROTOCOL_TIMEOUT_S:
            self.say(M.MAV_SEVERITY_CRITICAL, "Mission transfer timed out")
            self.state = IDLE
        f = self.flight
        if f.current != self._sent_current or t >= self._next_current:
            self._send_current(t, links)
        if f.reached != self._sent_reached:
            self._sent_reached, self._reached_repeats = f.reached, 0
            if f.reached >= 0:
                for link in links:
                    link.mav.mission_item_reached_send(f.reached)

    def _send_current(self, t: float, links: list[Any]) -> None:
        f = self.flight
        count = len(self.stored[MISSION])
        self._sent_current, self._next_current = f.current, t + CURRENT_EVERY_S
        repeat = count > 0 and f.reached >= 0 and self._reached_repeats < REACHED_REPEATS and (
            f.reached == self._sent_reached)
        if repeat:
            self._reached_repeats += 1
        for link in links:
            link.mav.mission_current_send(f.current, count if count > 0 else 0xFFFF, f.mission_state(), 0)
            if repeat:
                link.mav.mission_item_reached_send(f.reached)


def _src(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _lab_xy(geo, item: Item) -> tuple[float, float]:
    """Return the lab (x, y) of a global item's latitude/longitude (m)."""
    north, east = project(geo, item.x * 1e-7, item.y * 1e-7)
    x, y, _ = frames.ned_to_zup(north, east, 0.0)
    return x, y


_HANDLERS = {
    M.MAVLINK_MSG_ID_MISSION_COUNT: MissionManager._count_msg,
    M.MAVLINK_MSG_ID_MISSION_ITEM_INT: MissionManager._item_msg,
    M.MAVLINK_MSG_ID_MISSION_ITEM: MissionManager._item_msg,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: MissionManager._request_list,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_INT: MissionManager._request_msg,
    M.MAVLINK_MSG_ID_MISSION_REQUEST: MissionManager._request_msg,
    M.MAVLINK_MSG_ID_MISSION_ACK: MissionManager._ack_msg,
    M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: MissionManager._clear_msg,
    M.MAVLINK_MSG_ID_MISSION_SET_CURRENT: MissionManager._set_current_msg,
}
MESSAGE_IDS = tuple(_HANDLERS)
