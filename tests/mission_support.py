"""Test support for the mission protocol: a vehicle core and its MAVLink handler on in-memory links.

``MissionBench`` is the emulated vehicle without a socket or a loop: messages a client would send are packed
and parsed as on the wire (so they carry the client's system and component ids) and handed to the handler;
what the vehicle sends is parsed back from the links' buffers. Lab points become latitude/longitude with the
projection the vehicle uses (``firmware_model.px4.geo``), so a waypoint is where the test meant it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from firmware_model.px4.core import CoreConfig, VehicleCore  # noqa: E402
from firmware_model.px4.geo import PX4_SITL_HOME, reproject  # noqa: E402
from firmware_model.px4.geofence import FenceBox  # noqa: E402
from firmware_model.px4.handlers import MessageHandler  # noqa: E402
from firmware_model.px4.telemetry import API_INTERVALS, StreamSchedule  # noqa: E402

M = mavlink2
ROOM = FenceBox((-1.0, -1.0, 0.2), (1.0, 1.0, 2.0))  # the default profile's lab fence
CLIENT = (245, 190)
COMMANDER_S = 0.005


class MemoryLink:
    """A link whose datagrams stay in memory: ``mav`` writes into ``out``, ``received()`` parses them."""

    def __init__(self, sysid: int) -> None:
        self.out = bytearray()
        self.mav = M.MAVLink(self, srcSystem=sysid, srcComponent=1)
        self.reply_to = None
        self._parser = M.MAVLink(None)

    def write(self, data: bytes) -> None:
        self.out += data

    def received(self) -> list:
        """Return the messages sent since the last call (parsed as a client would)."""
        msgs = self._parser.parse_buffer(bytes(self.out)) or []
        self.out.clear()
        return msgs


class MissionBench:
    """A vehicle core with its message handler; the test is the client and the clock."""

    def __init__(self, fence: FenceBox | None = ROOM) -> None:
        self.core = VehicleCore(CoreConfig(fence=fence))
        self.link = MemoryLink(self.core.sysid)
        self.links = [self.link]
        self.schedules = [StreamSchedule(API_INTERVALS)]
        self.handler = MessageHandler(self.core, self)
        self._client = M.MAVLink(None, srcSystem=CLIENT[0], srcComponent=CLIENT[1])
        self._parser = M.MAVLink(None)
        self.run(0.05)

    def send(self, name: str, *fields) -> list:
        """Hand the client message ``name`` (pymavlink's ``<name>_encode`` fields) to the vehicle; return replies."""
        msg = getattr(self._client, f"{name}_encode")(*fields)
        (wire,) = self._parser.parse_buffer(msg.pack(self._client))
        self.handler.handle(self.link, wire)
        return self.link.received()

    def run(self, seconds: float) -> list:
        """Advance vehicle time by ``seconds``, tick by tick, as the loop does; return what the vehicle sent."""
        out = []
        end = self.core.t + seconds - 1e-9
        while self.core.t < end:
            self.core.stack.advance_to(self.core.t + COMMANDER_S)
            self.core.tick()
            self.handler.tick(self.core.t)
            out += self.link.received()
        return out

    def upload(self, items: list[tuple], mission_type: int = 0, as_int: bool = True) -> tuple[list, list]:
        """Upload ``items`` (frame, command, p1..p4, x, y, z) as a client does; return (ACK results, texts)."""
        replies = self.send("mission_count", self.core.sysid, 1, len(items), mission_type)
        acks, texts = _acks(replies), _texts(replies)
        while not acks:
            req = [m for m in replies if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST")]
            assert req, f"no request and no ACK: {replies}"
            seq = req[-1].seq
            frame, command, p1, p2, p3, p4, x, y, z = items[seq]
            kind = "mission_item_int" if as_int else "mission_item"
            replies = self.send(kind, self.core.sysid, 1, seq, frame, command, int(seq == 0), 1, p1, p2, p3, p4,
                                x, y, z, mission_type)
            acks, texts = _acks(replies), texts + _texts(replies)
        return acks, texts

    def download(self, mission_type: int = 0) -> list:
        """Download the stored list of ``mission_type`` with MISSION_REQUEST_INT; return its MISSION_ITEM_INTs."""
        replies = self.send("mission_request_list", self.core.sysid, 1, mission_type)
        (count,) = [m for m in replies if m.get_type() == "MISSION_COUNT"]
        items = []
        for seq in range(count.count):
            (item,) = [m for m in self.send("mission_request_int", self.core.sysid, 1, seq, mission_type)
                       if m.get_type() == "MISSION_ITEM_INT"]
            items.append(item)
        self.send("mission_ack", self.core.sysid, 1, M.MAV_MISSION_ACCEPTED, mission_type)
        return items


def lab_item(x: float, y: float, z: float, command: int = M.MAV_CMD_NAV_WAYPOINT, hold_s: float = 0.0,
             acceptance_m: float = 0.1) -> tuple:
    """Return a MISSION_ITEM_INT's fields for lab point (x, y) at ``z`` m above home (MAVSDK's frame 6)."""
    lat, lon = reproject(PX4_SITL_HOME, y, x)  # lab x is east, y north
    return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, hold_s, acceptance_m, 0.0, float("nan"),
            round(lat * 1e7), round(lon * 1e7), z)


def fence_vertex(x: float, y: float, count: int, inclusion: bool = True) -> tuple:
    """Return a fence polygon vertex item (MAVSDK's geofence plugin's shape) at lab point (x, y)."""
    lat, lon = reproject(PX4_SITL_HOME, y, x)
    cmd = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    return (M.MAV_FRAME_GLOBAL_INT, cmd, float(count), 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0)


def _acks(msgs: list) -> list[int]:
    return [m.type for m in msgs if m.get_type() == "MISSION_ACK"]


def _texts(msgs: list) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
