"""A Crazyflie behind cflib as the PX4-like core's ``FlightStack`` (firmware_model.px4.stack).

Connect: cflib's connection set-up (platform info, log and param TOCs, cached by CRC, all values)
must finish within 10 s, the firmware must speak CRTP protocol 12 or later (the supervisor port),
or nothing starts (FlightAborted, exit 1; nothing was armed). Two log blocks then stream the state:
stateEstimate.x/y/z/vx/vy/vz every 10 ms, stateEstimate.roll/pitch/yaw, pm.vbat, stabilizer.thrust and
supervisor.info every 20 ms. No log data for 0.5 s is a lost link: ``estimate_valid`` goes False
and the core's own failsafe acts; the Crazyflie's watchdog levels out after 500 ms and stops its
motors after 2 s underneath. While lost, the log blocks are reset and created again every 0.2 s:
the firmware deletes every log block once its radio has been silent for 1 s (logRunBlock resets
logging when crtpIsConnected() goes false), so without it no log data would ever come back; the first data
after a loss is a notice that the link is back (with the supervisor's refusal when it locked).

What the core asks becomes CRTP: a setpoint with velocity/acceleration is a fullState setpoint,
else a position setpoint, sent when it changed (at most every 2 ms) and at least every 100 ms (the
Crazyflie's watchdog); a goTo (the host's TYPEMASK_GOTO, ``go_to``) is one high-level go_to_2
(absolute, not linear), sent once per setpoint received; the first after a low-level stream is followed
by notify-setpoint-stop, which gives the high-level commander its priority back (a low-level setpoint
stopped its planner: commanderSetSetpoint; the go_to first, or the idle planner's null setpoint would
cut the motors for a tick); the planner then flies on its own, no keep-alive needed; during the core's
TAKEOFF and LAND modes the Crazyflie's high-level
commander flies (takeoff_2 at 0.5 m/s, hlCommander.vtoff; land_2 at 0.25 m/s to 5 cm below the
floor) and nothing low-level is sent; arm is the supervisor's arming request (a refusal is
reported in ``notices``; a locked, crashed or tumbled supervisor is named by ``arm_problem``
before the core arms); disarm is the stop
setpoint followed by notify-setpoint-stop, which releases the low-level stream: a stop setpoint left
in force keeps its priority and ages, its watchdog trips and the supervisor locks 2 s later (until
a power cycle); released, the idle high-level planner's null setpoint is fresh and the supervisor
goes Landed -> Reset -> ready to arm for the next session; closing skips cflib's parting zero-thrust
setpoint for the same reason. External estimates go out as external position packets (the core
hands position only). Parameters are the model's gain names (CF_PID_XY_KP ...) mapped to the firmware's
(posCtlPid.xKp and .yKp ...), the controller is stabilizer.controller.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.firmware_params import firmware_names
from firmware_model.crazyflie.simulator import VehicleState
from firmware_model.crtp.names import CONTROLLER_IDS, CONTROLLER_TYPES
from firmware_model.crtp.packet import PROTOCOL_VERSION
from trajectories.errors import FlightAborted, InputError

CONNECT_TIMEOUT_S = 10.0
LINK_LOST_S = 0.5
LOG_RESTART_S = 0.2  # s between attempts to start the log blocks again while lost (3 packets each)
KEEPALIVE_S = 0.1
CLOSE_DRAIN_S = 0.5  # s: what is queued for the radio leaves before the link closes
MIN_SEND_S = 0.002
HL_SPEED = 0.5  # m/s, hlCommander.vtoff default: takeoff
# Land: the finished landing idles the planner, which stops the motors wherever the vehicle is, and the
# controller trails the plan (8 cm at vland's 0.5 m/s: a 1.4-1.7 m/s drop, measured on the emulator; 1-2 cm
# at 0.25 m/s after a moving trajectory: 0.55-0.65 m/s). So the plan runs at 0.25 m/s to a point below the
# floor: the vehicle touches down while the plan still descends, and the core's landed detection disarms it.
HL_LAND_SPEED = 0.25  # m/s
LAND_BELOW_FLOOR_M = 0.05  # m
THRUST_PER_MOTOR_N = 0.12  # THRUST_MAX, platform_defaults_cf2.h: stabilizer.thrust 65535 -> 0.12 N per motor
LOW_BATTERY_V, LOW_BATTERY_S = 3.2, 1.0  # DEFAULT_BAT_LOW_VOLTAGE (cf2); held this long before it counts
_FAST = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z", "stateEstimate.vx", "stateEstimate.vy",
         "stateEstimate.vz")
_SLOW = ("stateEstimate.roll", "stateEstimate.pitch", "stateEstimate.yaw", "pm.vbat", "stabilizer.thrust",
         "supervisor.info")


def _quat_of(roll_deg: float, legacy_pitch_deg: float, yaw_deg: float) -> tuple[float, float, float, float]:
    r, p, y = math.radians(roll_deg) / 2, -math.radians(legacy_pitch_deg) / 2, math.radians(yaw_deg) / 2
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def _connect(uri: str, cache_dir: str | None, timeout_s: float):
    import cflib.crtp  # lazy: cflib (~0.3 s, USB/radio drivers), only when this runs
    from cflib.crazyflie import Crazyflie  # lazy: cflib (~0.3 s, USB/radio drivers), only when this runs

    cflib.crtp.init_drivers()
    cf = Crazyflie(rw_cache=cache_dir)
    done, failed = threading.Event(), list[str]()
    cf.fully_connected.add_callback(lambda _uri: done.set())
    def on_failed(_uri: str, msg: object) -> None:
        failed.append(str(msg))
        done.set()

    cf.connection_failed.add_callback(on_failed)
    cf.open_link(uri)
    end = time.monotonic() + timeout_s
    while not done.wait(0.05) and time.monotonic() < end:
        if 0 <= cf.platform.get_protocol_version() < PROTOCOL_VERSION:
            break  # known as soon as the platform service answered: no need to wait for the TOCs
    version = cf.platform.get_protocol_version()
    if 0 <= version < PROTOCOL_VERSION:
        cf.close_link()
        raise FlightAborted(f"--crazyflie {uri}: firmware too old: CRTP protocol {version}, the gateway needs "
                            f"{PROTOCOL_VERSION} (supervisor port); update the Crazyflie; nothing was armed")
    if not done.is_set() or failed:
        cf.close_link()
        msg = failed[0].splitlines()[0] if failed else ""
        if "Crazyradio" in msg or "radio" in msg.lower() and "find" in msg.lower():
            raise FlightAborted(f"--crazyflie {uri}: no Crazyradio found ({msg.strip()}); nothing was armed")
        if failed:
            raise FlightAborted(f"--crazyflie {uri}: connection failed: {msg.strip()}; nothing was armed")
        raise FlightAborted(f"--crazyflie {uri}: no answer within {timeout_s:g} s; nothing was armed")
    return cf


class CflibCrazyflie:
    """A connected Crazyflie as a ``FlightStack``; ``notices`` collects what the core must hear (arming refused...)."""

    controllers = tuple(CONTROLLERS)

    def __init__(self, uri: str, home: Sequence[float] = (0.0, 0.0, 0.0), cache_dir: str | None = None,
                 timeout_s: float = CONNECT_TIMEOUT_S) -> None:
        self.uri = uri
        self.home = tuple(home)
        self.cf = _connect(uri, cache_dir, timeout_s)
        self._t0 = time.monotonic()
        self._t = 0.0
        self._fast = (0.0,) * 6
        self._slow = (0.0, 0.0, 0.0, 4.2, 0.0, 0)
        self._fast_t: float | None = None
        self._slow_t = 0.0  # monotonic s of the last slow block (supervisor.info)
        self._armed = False
        self._arm_pending = False
        self._external = False
        self.in_hl_mode = False  # the core's TAKEOFF / LAND: the Crazyflie's high-level commander flies
        # the commander's takeoff height (the core's takeoff(z) gets its ramp's start)
        self.takeoff_z: float | None = None
        self.notices: list[str] = []
        self.sent = 0  # CRTP setpoints sent
        self.last_send_wall: float | None = None
        self._last_sp: tuple | None = None
        self._last_send = -math.inf
        self._low_active = False  # a low-level setpoint holds the commander's priority (notify-stop not sent since)
        self._last_goto: float | None = None  # vehicle s the last goTo sent arrived at the core
        self.gotos = 0  # high-level go_to commands sent
        self._low_since: float | None = None
        self._lost = False
        self._lost_at = 0.0  # monotonic s the link was found lost
        self._silent_since = 0.0  # monotonic s of the last log data before it was
        self._log_restarted = 0.0  # monotonic s of the last attempt to start the log blocks again
        self.cf.add_port_callback(9, self._supervisor_reply)  # CRTP_PORT_SUPERVISOR: arming answers
        self.cf.connection_lost.add_callback(lambda _uri, msg: self.notices.append(f"Crazyflie link lost: {msg}"))
        self._start_logs()
        self._controller = CONTROLLER_TYPES.get(int(float(self.cf.param.get_value("stabilizer.controller", 2.0))),
                                                "pid")

    def _start_logs(self) -> None:
        from cflib.crazyflie.log import LogConfig  # lazy: cflib (~0.3 s, USB/radio drivers), only when this runs

        for name, period, names, sink in (("kf_state", 10, _FAST, "_fast"), ("kf_att", 20, _SLOW, "_slow")):
            conf = LogConfig(name, period_in_ms=period)
            for n in names:
                conf.add_variable(n)
            conf.data_received_cb.add_callback(lambda ts, data, lc, names=names,
                                               sink=sink: self._on_log(sink, names, data))
            self.cf.log.add_config(conf)
            conf.start()

    def _on_log(self, sink: str, names: tuple[str, ...], data: dict) -> None:
        setattr(self, sink, tuple(data[n] for n in names))
        if sink == "_fast":
            self._fast_t = time.monotonic()
        else:
            self._slow_t = time.monotonic()

    def _supervisor_reply(self, pk) -> None:
        d = pk.data
        if pk.channel == 1 and len(d) >= 3 and d[0] == 0x81:  # CMD_ARM_SYSTEM | RESPONSE: success, is armed
            if (self._armed or self._arm_pending) and not d[2]:
                self._armed = False
                self.notices.append("Crazyflie refused to arm (supervisor: not ready, locked or tumbled)")
            self._arm_pending = False

    # --- clock and state ---------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._t

    @property
    def controller(self) -> str:
        return self._controller

    @property
    def armed(self) -> bool:
        return self._armed

    @property
    def estimate_valid(self) -> bool:
        return self._fast_t is not None and time.monotonic() - self._fast_t < LINK_LOST_S

    @property
    def battery_v(self) -> float:
        return float(self._slow[3])

    def advance_to(self, t: float) -> None:
        """Take note of vehicle time (the Crazyflie flies on its own); watch the link and the battery."""
        self._t = t
        self._watch_link()
        if self.battery_v < LOW_BATTERY_V and self._armed:
            self._low_since = t if self._low_since is None else self._low_since
            if t - self._low_since >= LOW_BATTERY_S:
                self.notices.append(f"Crazyflie battery low: {self.battery_v:.2f} V")
                self._low_since = math.inf  # once
        elif self._low_since != math.inf:
            self._low_since = None

    def _watch_link(self) -> None:
        """Note a lost link once; while lost, start the log blocks again; note its return once (the first data)."""
        lost = self._fast_t is not None and not self.estimate_valid
        now = time.monotonic()
        if lost and not self._lost:
            self.notices.append(f"Crazyflie link lost: no log data for {LINK_LOST_S:g} s")
            self._lost, self._lost_at, self._silent_since = True, now, self._fast_t or now
        elif self._lost and not lost and self._slow_t > self._lost_at:  # both blocks fresh: supervisor.info too
            why = self.arm_problem()
            self.notices.append(f"Crazyflie link back after {now - self._silent_since:.1f} s without log data"
                                + (f": {why}" if why else ""))
            self._lost = False
        if lost and now - self._log_restarted >= LOG_RESTART_S:
            self._log_restarted = now
            self._restart_logs()

    def _restart_logs(self) -> None:
        """Reset the log blocks on both sides (the firmware has, after 1 s of silence) and create them again."""
        if self.cf.link is None:
            return  # cflib closed the link (connection lost): nothing can be sent any more
        try:
            self.cf.log.reset()
            self._start_logs()
        except AttributeError:  # cflib closed the link meanwhile (its thread): LogConfig.start finds no cf
            return

    def estimate(self) -> VehicleState:
        x, y, z, vx, vy, vz = (float(v) for v in self._fast)
        roll, pitch, yaw, _, thrust, info = self._slow
        f = max(0.0, float(thrust)) / 65535.0 * THRUST_PER_MOTOR_N
        # on the floor: the supervisor says not flying (no motor above idle for 2 s), or it is down there and still
        landed = not (int(info) >> 4) & 1 or (z - self.home[2] < 0.03 and abs(vz) < 0.25)
        return VehicleState(self._t, (x, y, z), (vx, vy, vz), _quat_of(roll, pitch, yaw), (0.0, 0.0, 0.0),
                            (f, f, f, f), landed)

    def truth(self) -> VehicleState:
        return self.estimate()

    # --- commands ----------------------------------------------------------------------------
    def set_setpoint(self, pos, vel, acc, yaw) -> None:
        if self.in_hl_mode or not self._armed:
            return
        sp = (tuple(pos), None if vel is None else tuple(vel), None if acc is None else tuple(acc), float(yaw))
        now = time.monotonic()
        if (sp == self._last_sp and now - self._last_send < KEEPALIVE_S) or now - self._last_send < MIN_SEND_S:
            return
        c = self.cf.commander
        if vel is None and acc is None:
            c.send_position_setpoint(sp[0][0], sp[0][1], sp[0][2], math.degrees(sp[3]))
        else:
            q = (0.0, 0.0, math.sin(sp[3] / 2), math.cos(sp[3] / 2))  # x, y, z, w: heading only
            c.send_full_state_setpoint(sp[0], sp[1] or (0.0, 0.0, 0.0), sp[2] or (0.0, 0.0, 0.0), q, 0.0, 0.0, 0.0)
        self._last_sp, self._last_send, self.last_send_wall = sp, now, now
        self._low_active = True
        self.sent += 1

    def go_to(self, pos, yaw: float, duration_s: float, stamp: float) -> None:
        """Send one high-level go_to to ``pos`` (m) and ``yaw`` (rad) over ``duration_s``, once per ``stamp``."""
        if self.in_hl_mode or not self._armed or stamp == self._last_goto:
            return
        self._last_goto = stamp
        self.cf.high_level_commander.go_to(float(pos[0]), float(pos[1]), float(pos[2]), float(yaw), float(duration_s))
        if self._low_active:
            self.cf.commander.send_notify_setpoint_stop()
            self._low_active = False
        self._last_sp = None
        self.last_send_wall = time.monotonic()
        self.gotos += 1

    def arm(self) -> None:
        self._armed = True
        self.cf.supervisor.send_arming_request(True)

    def request_arming(self) -> None:
        """Ask the supervisor to arm now (PX4 armed), motors still off: a refusal comes back as a notice."""
        self._arm_pending = True
        self.cf.supervisor.send_arming_request(True)

    def arm_problem(self) -> str | None:
        """Return why the supervisor would refuse to arm (supervisor.info: locked, crashed, tumbled), or None."""
        info = int(self._slow[5])
        if info >> 6 & 1:
            return "supervisor locked (a watchdog timeout or emergency stop): power-cycle the Crazyflie"
        if info >> 7 & 1:
            return "supervisor crashed: level it and recover, or power-cycle it"
        if info >> 5 & 1:
            return "supervisor tumbled: put it upright"
        return None

    def disarm(self) -> None:
        self._armed = False
        self._stop_motors()

    def _stop_motors(self) -> None:
        """Stop setpoint (motors off now), then release the low-level stream: no stale setpoint locks the supervisor."""
        self.cf.commander.send_stop_setpoint()
        self.cf.commander.send_notify_setpoint_stop()

    def takeoff(self, z: float) -> None:
        est = self.estimate()
        z = z if self.takeoff_z is None else self.takeoff_z
        self.cf.commander.send_notify_setpoint_stop()  # let the high-level commander's setpoints win again
        self.cf.high_level_commander.takeoff(z, max(1.0, abs(z - est.pos[2]) / HL_SPEED))

    def land(self) -> None:
        est = self.estimate()
        self.cf.commander.send_notify_setpoint_stop()
        to = self.home[2] - LAND_BELOW_FLOOR_M
        self.cf.high_level_commander.land(to, max(1.0, abs(est.pos[2] - to) / HL_LAND_SPEED))

    def use_external_estimate(self, on: bool) -> None:
        self._external = bool(on)

    def set_external_estimate(self, pos, vel) -> None:
        if self._external:
            self.cf.extpos.send_extpos(float(pos[0]), float(pos[1]), float(pos[2]))

    # --- parameters --------------------------------------------------------------------------
    def _where(self, name: str) -> tuple[str, list[str]]:
        for cname, spec in CONTROLLERS.items():
            if any(g.name == name for g in spec.gains):
                names = [n for n in firmware_names(cname, name) if self.cf.param.toc.get_element_by_complete_name(n)]
                if names:
                    return cname, names

        raise InputError(f"parameter {name}: the Crazyflie has no firmware parameter for it")

    def parameters(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for spec in CONTROLLERS.values():
            for g in spec.gains:
                try:
                    out.setdefault(g.name, self.get_param(g.name))
                except Exception:  # noqa: BLE001 (a gain this firmware does not have is simply not offered)
                    continue
        return out

    def get_param(self, name: str) -> float:
        _, names = self._where(name)
        return float(self.cf.param.get_value(names[0], 2.0))

    def set_param(self, name: str, value: float) -> None:
        _, names = self._where(name)
        for n in names:
            self.cf.param.set_value(n, value)

    def switch_controller(self, name: str) -> None:
        self.cf.param.set_value("stabilizer.controller", CONTROLLER_IDS[name])
        self._controller = name

    def close(self) -> None:
        try:
            if self._armed:  # on the ground, or a second signal: the gateway lands first (GatewayVehicle.stop_now)
                self._stop_motors()
            queue = getattr(self.cf.link, "out_queue", None)  # the radio driver's: closing it drops what waits
            end = time.monotonic() + CLOSE_DRAIN_S
            while queue is not None and not queue.empty() and time.monotonic() < end:
                time.sleep(0.005)
        finally:
            # cflib's close_link sends a zero-thrust legacy setpoint first: a stop setpoint at CRTP priority that
            # ages and locks the supervisor 2 s later if it still counts as flying; close the driver ourselves
            link, self.cf.link = self.cf.link, None
            if link is not None:
                link.close()
            self.cf.close_link()
