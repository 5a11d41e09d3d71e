"""The host's MAVLink link to one vehicle: receive thread, GCS heartbeat, commands, setpoints, tlog.

One place owns the protocol concerns of the host side: the
connection by pymavlink URL (``udpin:0.0.0.0:14540+N`` for emulated instance
N, PX4 SITL and companion set-ups; ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
``serial:DEV:BAUD``), a receive thread that keeps the latest vehicle state, a
1 Hz GCS heartbeat (MAVSDK and PX4 drop a peer after 3 s of silence), command
sending with MAVSDK's retry policy (0.5 s timeout, 3 tries, then give up)
awaiting COMMAND_ACK, mode requests and takeoff through the vehicle's dialect
(``hil.vehicle.dialect``, chosen from the first HEARTBEAT.autopilot), and MAVLink 2
signing. It implements ``hil.vehicle.interface.Vehicle``. Every message, both ways, is appended to ``session.tlog``
in the standard tlog format (8-byte big-endian microseconds since the Unix
epoch + the raw packet), which ``mavutil.mavlink_connection(path)`` and
MAVProxy read.
"""

from __future__ import annotations

import contextlib
import io
import os
import socket
import struct
import threading
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Callable

from firmware_model.wire import frames, mavlink
from firmware_model.wire.frames import Vec3
from firmware_model.wire.statustext import StatusTexts
from firmware_model.wire.vehicle_url import serial_device
from hil.vehicle.command import PendingCommand
from hil.vehicle.dialect import dialect_for
from hil.vehicle.interface import Dialect, FlightMode, VehicleStatus
from hil.vehicle.tlog import Tlog
from trajectories.errors import FlightAborted, InputError

if TYPE_CHECKING:
    from firmware_model.wire.mavlink import MavMessage

ACK_TIMEOUT_S = 0.5  # MAVSDK's default command timeout
UDP_RCVBUF_BYTES = 8 << 20  # B asked for a udp: link's receive buffer (capped by net.core.rmem_max)
# sends of one command before giving up. MAVSDK's MavlinkCommandSender gives 3; at 20 % loss each way
# one exchange fails 36 % of the time and 3 tries give up 4.7 % of commands (fly
# aborts at arming). 6 tries (3 s) give up 0.2 %; a retry is harmless: the vehicle answers it without acting twice.
ACK_TRIES = 6
REASON_WAIT_S = 0.3  # s a refusal waits for its STATUSTEXT reason (PX4 sends it and the ACK independently)

class MavlinkClient:
    """A MAVLink 2 link to one vehicle, recorded to a tlog; thread-safe for sending."""

    def __init__(self, url: str, *, tlog_path: str | os.PathLike | None = None,
                 signing_key: bytes | None = None) -> None:
        os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its wire protocol
        from pymavlink import mavutil  # lazy: pymavlink (~0.3 s: its generated dialect), only when this runs

        self.url = url
        device, baud = serial_device(url)
        if device.startswith("udpin:"):
            refuse_shared_udp_port(url, device[len("udpin:"):])
        try:
            self.conn = open_quietly(url, device, baud)
        except FlightAborted:  # a tcp: vehicle that is not there: the flight cannot start (exit 1)
            raise
        except Exception as exc:  # pymavlink raises bare OSError/SerialException/ValueError by transport
            raise InputError(f"--vehicle {url}: cannot open the MAVLink link: {exc}") from None
        self._mavlink = mavutil.mavlink
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None)
        self._send_lock = threading.Lock()
        self._tlog = Tlog(tlog_path) if tlog_path is not None else None
        self._status = VehicleStatus()
        self._status_lock = threading.Lock()
        self._acks: dict[int, tuple[int, float]] = {}  # command id -> (result, monotonic)
        self._ack_cond = threading.Condition()
        self._params: dict[str, tuple[float, float]] = {}  # PARAM_VALUE name -> (value, monotonic)
        self._statustexts = StatusTexts()  # chunked texts reassembled by id
        self._listeners: list[Callable[[MavMessage, float], None]] = []
        self._send_listeners: list[Callable[[MavMessage], None]] = []
        self._stop = threading.Event()
        self.received = 0
        self.sent = 0
        self.sent_heartbeats = 0
        self.listener_error: str | None = None  # the first failure of a receive-thread listener
        self.target_system = 0
        self._dialect: Dialect | None = None
        self._rx = threading.Thread(target=self._receive_loop, name="mavlink-rx", daemon=True)
        self._hb = threading.Thread(target=self._heartbeat_loop, name="mavlink-gcs-heartbeat", daemon=True)
        self._rx.start()
        self._hb.start()

    # -- lifecycle -------------------------------------------------------
    def close(self) -> None:
        """Stop the threads, flush and close the tlog and the link."""
        self._stop.set()
        for th in (self._rx, self._hb):
            if th.is_alive() and th is not threading.current_thread():
                th.join(timeout=1.0)
        if self._tlog is not None:
            self._tlog.close()
        try:
            self.conn.close()
        except OSError:
            pass

    def add_listener(self, fn: Callable[[MavMessage, float], None]) -> None:
        """Call ``fn(msg, monotonic_s)`` from the receive thread for every vehicle message."""
        self._listeners.append(fn)

    def add_send_listener(self, fn: Callable[[MavMessage], None]) -> None:
        """Call ``fn(msg)`` for every message sent (from the sending thread, after it left)."""
        self._send_listeners.append(fn)

    # -- recording -------------------------------------------------------
    @property
    def tlog_error(self) -> str | None:
        """The write error that stopped session.tlog (a full disk), or None."""
        return self._tlog.error if self._tlog is not None else None

    def _record(self, buf: bytes) -> None:
        if self._tlog is not None:
            self._tlog.write(buf)

    def send(self, msg: MavMessage, at: Callable[[], float | None] | None = None) -> float | None:
        """Send one pymavlink message object and record it to the tlog; return ``at``'s deadline (else None).

        ``at``: pymavlink packs the message (sequence number, CRC, signature) holding the link, then
        its write waits for ``at()``; None aborts the write and the sequence number is not taken."""
        mav = self.conn.mav
        with self._send_lock:
            gate = None if at is None else DeadlineGate(mav.file, at)
            if gate is not None:
                mav.file = gate
            try:
                mav.send(msg)
            except WaitStopped:
                return None
            except OSError:
                # The peer's port vanished (ECONNREFUSED on udpout/tcp): the link monitor reports it.
                return None if gate is None else gate.deadline
            finally:
                if gate is not None:
                    mav.file = gate.file
            self.sent += 1
            self._record(msg.get_msgbuf())
        self._notify(self._send_listeners, msg)
        return None if gate is None else gate.deadline

    # -- receiving -------------------------------------------------------
    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, struct.error, ValueError, TypeError, IndexError):
                # A truncated or garbled datagram, or a transport hiccup: drop it like PX4 does.
                time.sleep(0.01)
                continue
            if msg is None:
                continue
            mtype = msg.get_type()
            if mtype == "BAD_DATA":
                continue
            now = time.monotonic()
            self.received += 1
            self._record(msg.get_msgbuf())
            self._handle(msg, mtype, now)
            self._notify(self._listeners, msg, now)

    def _notify(self, listeners: list, *args: Any) -> None:
        for fn in listeners:
            try:
                fn(*args)
            except Exception as exc:  # a recorder failing (disk full) must not silence the link or the stream
                if self.listener_error is None:
                    self.listener_error = f"{type(exc).__name__}: {exc}"

    def _handle(self, msg: MavMessage, mtype: str, now: float) -> None:
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            if msg.get_srcComponent() != mavlink.AUTOPILOT_COMPID or msg.type == self._mavlink.MAV_TYPE_GCS:
                return
            if self.target_system == 0:
                self.target_system = src
                self._dialect = dialect_for(int(msg.autopilot))
            if src != self.target_system:
                return
            with self._status_lock:
                self._status = with_heartbeat(self._status, msg, now, self._dialect)
            return
        if self.target_system and src != self.target_system:
            return
        if mtype == "COMMAND_ACK":
            with self._ack_cond:
                self._acks[int(msg.command)] = (int(msg.result), now)
                self._ack_cond.notify_all()
            return
        if mtype == "PARAM_VALUE":
            name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
            value = float(msg.param_value)
            if msg.param_type == self._mavlink.MAV_PARAM_TYPE_INT32:  # PX4 sends ints bytewise in the float
                value = float(struct.unpack("<i", struct.pack("<f", value))[0])
            with self._ack_cond:
                self._params[name.rstrip("\x00")] = (value, now)
                self._ack_cond.notify_all()
            return
        if mtype == "STATUSTEXT":
            self._statustexts.add(msg, now)
            return
        with self._status_lock:
            self._status = with_telemetry(self._status, msg, mtype, now)

    def status(self) -> VehicleStatus:
        """Return the latest vehicle state (an immutable snapshot)."""
        return self._status

    @property
    def dialect(self) -> Dialect | None:
        """Return the dialect of the vehicle's autopilot (from its first heartbeat), or None."""
        return self._dialect

    def _need_dialect(self) -> Dialect:
        d = self._dialect
        if d is None:
            what = "no heartbeat yet" if not self._status.heartbeats else f"MAV_AUTOPILOT {self._status.autopilot}"
            raise FlightAborted(f"--vehicle {self.url}: no autopilot dialect for this vehicle ({what}); "
                                "kickflight speaks PX4")
        return d

    def statustexts_since(self, t_monotonic: float) -> list[str]:
        """Return the vehicle's texts (chunked STATUSTEXT reassembled) begun after ``t_monotonic``, oldest first."""
        return self._statustexts.since(t_monotonic)

    def reason_since(self, t_monotonic: float, wait_s: float = REASON_WAIT_S) -> str | None:
        """Return the vehicle's latest text begun after ``t_monotonic``, waiting up to ``wait_s`` for one; else None.

        For quoting why a command was refused: PX4 publishes the reason and the
        COMMAND_ACK independently, so the text may arrive just after the ACK.
        """
        deadline = time.monotonic() + wait_s
        while True:
            texts = self._statustexts.since(t_monotonic)
            if texts or time.monotonic() >= deadline:
                return texts[-1] if texts else None
            time.sleep(0.01)

    def wait_heartbeat(self, timeout_s: float) -> VehicleStatus:
        """Return the status once a vehicle heartbeat arrived; FlightAborted after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            s = self._status
            if s.heartbeats > 0:
                return s
            time.sleep(0.02)
        raise FlightAborted(f"--vehicle {self.url}: no vehicle heartbeat within {timeout_s:g} s "
                            "(is the vehicle running and sending to this address?)")

    # -- sending -----------------------------------------------------------
    def _heartbeat_loop(self) -> None:
        mav = self._mavlink
        while not self._stop.wait(1.0 if self.sent_heartbeats else 0.0):
            msg = self.conn.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                 mav.MAV_STATE_ACTIVE)
            self.send(msg)
            self.sent_heartbeats += 1

    def command_start(self, command: int, params: tuple[float, ...] = (), *, name: str | None = None,
                      timeout_s: float = ACK_TIMEOUT_S, tries: int = ACK_TRIES) -> "PendingCommand":
        """Send COMMAND_LONG ``command`` now and return a handle to poll for its COMMAND_ACK.

        Polling retries as MAVSDK does, so a caller can keep streaming
        setpoints while a command is in flight (PX4 leaves OFFBOARD when the
        stream pauses for COM_OF_LOSS_T).
        """
        p = tuple(float(v) for v in params) + (0.0,) * (7 - len(params))
        pending = PendingCommand(self, command, p, name or self._command_name(command), timeout_s, tries, self.url)
        pending.send()
        return pending

    def command(self, command: int, params: tuple[float, ...] = (), *, name: str | None = None,
                timeout_s: float = ACK_TIMEOUT_S, tries: int = ACK_TRIES) -> int:
        """Return the MAV_RESULT of COMMAND_LONG ``command``, retried as MAVSDK does (blocking).

        Raises FlightAborted when no COMMAND_ACK arrives after ``tries``
        sends; a repeated command carries an incremented ``confirmation``.
        """
        pending = self.command_start(command, params, name=name, timeout_s=timeout_s, tries=tries)
        while True:
            result = pending.poll()
            if result is not None:
                return result
            with self._ack_cond:
                self._ack_cond.wait(0.02)

    def take_ack(self, command: int, since: float) -> int | None:
        """Return the MAV_RESULT of ``command`` acknowledged after monotonic ``since``, or None.

        An IN_PROGRESS answer is returned once and forgotten, so the next poll waits for the final one.
        """
        with self._ack_cond:
            ack = self._acks.get(command)
            result = ack[0] if ack is not None and ack[1] >= since else None
            if result == mavlink.MAV_RESULT_IN_PROGRESS:
                self._acks.pop(command, None)
            return result

    def send_command_long(self, command: int, confirmation: int, params: tuple[float, ...]) -> None:
        """Send one COMMAND_LONG to the vehicle's autopilot."""
        self.send(self.conn.mav.command_long_encode(self.target_system or 1, mavlink.AUTOPILOT_COMPID, command,
                                                    confirmation, *params))

    def _command_name(self, command: int) -> str:
        entry = self._mavlink.enums["MAV_CMD"].get(command)
        return entry.name if entry is not None else f"MAV_CMD {command}"

    def set_mode_start(self, mode: FlightMode) -> "PendingCommand":
        """Start MAV_CMD_DO_SET_MODE for a neutral mode, encoded by the vehicle's dialect."""
        return self.command_start(self._mavlink.MAV_CMD_DO_SET_MODE, self._need_dialect().set_mode_params(mode),
                                  name=f"set mode {mode.name}")

    def set_mode(self, mode: FlightMode) -> int:
        """Return the MAV_RESULT of MAV_CMD_DO_SET_MODE for a neutral mode (blocking)."""
        pending = self.set_mode_start(mode)
        while (result := pending.poll()) is None:
            time.sleep(0.01)
        return result

    def prepare_takeoff(self, climb_m: float) -> None:
        """Before arming: set up a takeoff by the dialect's recipe, climbing ``climb_m`` above where it stands."""
        self._need_dialect().prepare_takeoff(self, climb_m)

    def takeoff(self) -> int:
        """Return the MAV_RESULT of the takeoff ``prepare_takeoff`` set up."""
        return self._need_dialect().takeoff(self)

    def arm(self, on: bool = True, force: bool = False) -> int:
        """Return the MAV_RESULT of arming (or disarming; ``force`` disarms even in the air)."""
        return self.command(self._mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                            (1.0 if on else 0.0, float(mavlink.FORCE_DISARM_MAGIC) if force else 0.0),
                            name="arm" if on else ("force disarm" if force else "disarm"))

    def disarm_start(self, force: bool = False) -> "PendingCommand":
        """Send a disarm now (``force``: even in the air, PX4's 21196) and return its pending handle."""
        return self.command_start(self._mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                  (0.0, float(mavlink.FORCE_DISARM_MAGIC) if force else 0.0),
                                  name="force disarm" if force else "disarm")

    def land_start(self) -> "PendingCommand":
        """Send MAV_CMD_NAV_LAND now and return its pending handle."""
        return self.command_start(self._mavlink.MAV_CMD_NAV_LAND, name="land")

    def land_and_wait(self) -> int:
        """Return the MAV_RESULT of MAV_CMD_NAV_LAND (blocking, retried)."""
        return self.command(self._mavlink.MAV_CMD_NAV_LAND, name="land")

    def set_param(self, name: str, value: float, *, timeout_s: float = ACK_TIMEOUT_S, tries: int = ACK_TRIES) -> float:
        """Set a REAL32 parameter with PARAM_SET; return the value the vehicle echoes in PARAM_VALUE.

        Retried like commands; FlightAborted when no echo arrives or the
        vehicle keeps another value (it refused the new one).
        """
        mav = self._mavlink
        echoed: float | None = None
        for _ in range(tries):
            sent_at = time.monotonic()
            self.send(self.conn.mav.param_set_encode(self.target_system or 1, mavlink.AUTOPILOT_COMPID,
                                                     name.encode("ascii"),
                                                     float(value), mav.MAV_PARAM_TYPE_REAL32))
            with self._ack_cond:
                end = sent_at + timeout_s
                while (got := self._params.get(name)) is None or got[1] < sent_at:
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    self._ack_cond.wait(left)
            if got is not None and got[1] >= sent_at:
                echoed = got[0]
                if abs(echoed - value) <= 1e-6 * max(1.0, abs(value)):
                    return echoed
        if echoed is None:
            raise FlightAborted(f"--vehicle {self.url}: PARAM_SET {name}: no PARAM_VALUE after {tries} tries")
        raise FlightAborted(f"--vehicle {self.url}: PARAM_SET {name} = {value:g} refused "
                            f"(the vehicle keeps {echoed:g})")

    def send_setpoint(self, pos: tuple[float, float, float], vel: tuple[float, float, float] | None = None,
                      acc: tuple[float, float, float] | None = None, yaw: float = 0.0,
                      time_boot_ms: int = 0, at: Callable[[], float | None] | None = None,
                      goto_s: float | None = None) -> float | None:
        """Send SET_POSITION_TARGET_LOCAL_NED from a z-up lab setpoint (m, m/s, m/s^2, rad; hil.vehicle.client).

        ``goto_s``: send it as a high-level goTo to ``pos`` over that many s (TYPEMASK_GOTO, docs/CONTRACT.md).

        ``at``: the frame's deadline, a wait that returns it (a monotonic time) or None. The
        message is encoded and packed (sequence number, CRC, signature) and the link held
        first, so the deadline is followed only by ``sendto``: packing costs ~0.25 ms at
        30 Hz, where caches are cold at every frame (bench fly). Returns what ``at``
        returned; None sends nothing. Without ``at`` it is sent at once and None returned.
        """
        return self.send(setpoint_message(self.conn.mav, self.target_system or 1, pos, vel, acc, yaw, time_boot_ms,
                                          goto_s), at=at)

    def result_name(self, result: int) -> str:
        """Return MAV_RESULT_<NAME> of a COMMAND_ACK result."""
        return mavlink.result_name(result)


# -- The host's setpoint on the wire: SET_POSITION_TARGET_LOCAL_NED from a z-up lab setpoint, written at its deadline.
def setpoint_message(mav: Any, target_system: int, pos: Vec3, vel: Vec3 | None, acc: Vec3 | None, yaw: float,
                     time_boot_ms: int, goto_s: float | None = None) -> MavMessage:
    """Return the pymavlink message for a setpoint (m, m/s, m/s^2, rad; z-up lab frame) encoded by ``mav``.

    A goTo (``goto_s``, s) is position only with TYPEMASK_GOTO, its duration in the yaw_rate field."""
    n, e, d = frames.zup_to_ned(*pos)
    yaw_rate = 0.0
    if goto_s is not None:
        mask = mavlink.TYPEMASK_GOTO_POSITION
        vn = ve = vd = an = ae = ad = 0.0
        yaw_rate = float(goto_s)
    elif vel is not None and acc is not None:
        mask = mavlink.TYPEMASK_POSITION_VELOCITY_ACCEL
        vn, ve, vd = frames.zup_to_ned(*vel)
        an, ae, ad = frames.zup_to_ned(*acc)
    else:
        mask = mavlink.TYPEMASK_POSITION
        vn = ve = vd = an = ae = ad = 0.0
    return mav.set_position_target_local_ned_encode(
        int(time_boot_ms) & 0xFFFFFFFF, target_system, mavlink.AUTOPILOT_COMPID, mavlink.MAV_FRAME_LOCAL_NED, mask,
        n, e, d, vn, ve, vd, an, ae, ad, frames.yaw_zup_to_ned(yaw), yaw_rate)


class WaitStopped(Exception):
    """A frame's deadline wait returned None: the packed frame is not written."""


class DeadlineGate:
    """A link file whose write waits for the frame's deadline (``at()``) first; None raises WaitStopped."""

    def __init__(self, file: Any, at: Callable[[], float | None]) -> None:
        self.file, self.at = file, at
        self.deadline: float | None = None

    def write(self, buf: bytes) -> Any:
        self.deadline = self.at()
        if self.deadline is None:
            raise WaitStopped
        return self.file.write(buf)


# -- The vehicle's MAVLink telemetry folded into ``hil.vehicle.interface.VehicleStatus`` (pure functions, NED -> z-up
# here).
def with_heartbeat(s: VehicleStatus, msg: MavMessage, now: float, dialect: Dialect | None) -> VehicleStatus:
    """Return ``s`` updated by a HEARTBEAT received at monotonic ``now`` (mode decoded by ``dialect``)."""
    cm = int(msg.custom_mode)
    mode = dialect.mode_of(cm) if dialect is not None else None
    return replace(
        s, sysid=msg.get_srcSystem(), autopilot=int(msg.autopilot), heartbeat_wall=now, heartbeats=s.heartbeats + 1,
        custom_mode=cm, mode=mode,
        mode_name=dialect.mode_name(cm) if dialect is not None and mode is not None else str(cm),
        armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED), system_status=int(msg.system_status))


def with_telemetry(s: VehicleStatus, msg: MavMessage, mtype: str, now: float) -> VehicleStatus:
    """Return ``s`` updated by one telemetry message of type ``mtype`` received at monotonic ``now``."""
    tb = getattr(msg, "time_boot_ms", None)
    if tb is not None and mtype != "SET_POSITION_TARGET_LOCAL_NED":
        s = replace(s, time_boot_ms=max(s.time_boot_ms, int(tb)))
    if mtype == "LOCAL_POSITION_NED":
        return replace(s, position_wall=now, position_boot_ms=int(msg.time_boot_ms),
                       pos_zup=frames.ned_to_zup(msg.x, msg.y, msg.z), vel_zup=frames.ned_to_zup(msg.vx, msg.vy,
                                                                                                 msg.vz))
    if mtype == "ATTITUDE_QUATERNION":
        return replace(s, quat_zup=frames.quat_ned_to_zup(msg.q1, msg.q2, msg.q3, msg.q4))
    if mtype == "EXTENDED_SYS_STATE":
        return replace(s, landed_state=int(msg.landed_state))
    if mtype == "SYS_STATUS":
        return replace(s, sensors_present=int(msg.onboard_control_sensors_present),
                       sensors_enabled=int(msg.onboard_control_sensors_enabled),
                       sensors_health=int(msg.onboard_control_sensors_health), sys_status_wall=now)
    return s


# -- Opening the host's pymavlink connection without its noise: tcp: vehicles that are not there, stdout prints.
TCP_CONNECT_S = 3.0  # s a tcp: vehicle has to accept the connection (well within the 15 s heartbeat wait of udp)


def await_tcp_listener(url: str, hostport: str, timeout_s: float = TCP_CONNECT_S) -> None:
    """Return once something accepts TCP connections at HOST:PORT; FlightAborted (one line) after ``timeout_s``.

    A vehicle that is not there is a flight that cannot start (exit 1, as a udp
    vehicle that never sends a heartbeat), not a malformed option; pymavlink
    itself would retry silently-but-for-stdout and then raise a bare OSError.
    """
    host, _, port = hostport.rpartition(":")
    if not port.isdigit():
        raise InputError(f"--vehicle {url}: expected tcp:HOST:PORT")
    deadline = time.monotonic() + timeout_s
    why = "no answer"
    while True:
        try:
            socket.create_connection((host or "127.0.0.1", int(port)), timeout=0.5).close()
            return
        except OSError as exc:
            why = exc.strerror or str(exc)
        if time.monotonic() >= deadline:
            raise FlightAborted(f"--vehicle {url}: no vehicle accepts TCP connections there ({why.lower()}) "
                                f"within {timeout_s:g} s (is it running and listening on that port?)")
        time.sleep(0.25)


def open_quietly(url: str, device: str, baud: int) -> Any:
    """Return pymavlink's connection to ``device`` (a tcp: one probed first), printing nothing on stdout."""
    from pymavlink import mavutil  # lazy: pymavlink (~0.3 s: its generated dialect), only when this runs

    if device.startswith("tcp:"):
        await_tcp_listener(url, device[len("tcp:"):])
    with contextlib.redirect_stdout(io.StringIO()):
        conn = mavutil.mavlink_connection(device, baud=baud, source_system=mavlink.GCS_SYSID,
                                          source_component=mavlink.GCS_COMPID, dialect="common", autoreconnect=True)
    if isinstance(getattr(conn, "port", None), socket.socket) and conn.port.type == socket.SOCK_DGRAM:
        # A vehicle sends one message per datagram (PX4's send_finish); the default 212 KB buffer holds 256 of
        # them, 1.6 s of an emulator's stream, so a receive thread descheduled that long on a busy host lost the
        # COMMAND_ACK that landed in the full buffer ("arm: no COMMAND_ACK after 6 tries"). The kernel caps it
        # at net.core.rmem_max.
        conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, UDP_RCVBUF_BYTES)
    return conn


def refuse_shared_udp_port(url: str, hostport: str) -> None:
    """InputError if another process listens on this UDP port.

    pymavlink binds udpin sockets with SO_REUSEADDR, so a second host on the
    same port would silently share the vehicle's datagrams with the first
    (two sessions commanding one vehicle). A probe bound without it fails
    with EADDRINUSE while anyone else holds the port.
    """
    host, _, port = hostport.rpartition(":")
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", int(port)))
    except OSError as exc:
        raise InputError(f"--vehicle {url}: UDP port {port} is already in use ({exc.strerror}): another hil fly, "
                         "MAVSDK or ground station listens there; use another --instance") from None
    except ValueError:
        raise InputError(f"--vehicle {url}: expected udpin:HOST:PORT") from None
    finally:
        probe.close()
