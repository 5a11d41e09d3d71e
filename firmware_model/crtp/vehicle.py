"""The emulated Crazyflie behind CRTP, socket-free: packets in, packets out, one commander tick at a time.

``CrtpVehicle.handle(packet)`` answers one packet at the current vehicle time; ``tick()`` runs the
firmware's commander step (every 5 ms of vehicle time, by the server): which setpoint is in force
(a low-level one at COMMANDER_PRIORITY_CRTP, else the high-level planner's), the supervisor, what
the simulator is told (motors off, or a position setpoint with its packet's time stamp so the
simulator's own watchdog levels out after 500 ms and stops after 2 s), then the due log packets.

With a lab fence (``hil emulate --face crtp``: the profile's ``[fence]``), the target in force is
checked every tick by the same geofence as the PX4-like vehicle's (`firmware_model.px4.geofence`,
GF_ACTION Hold): a target outside (a low-level setpoint, a high-level takeoff or go-to) is not
flown, the vehicle holds the last target it accepted (where it stands, if none), and the console
says so once per breach. The stock firmware has no geofence: this is the lab's, on the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_model.crazyflie.controllers import CONTROLLERS, pid
from firmware_model.crazyflie.decks import DeckSensors
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2
from firmware_model.crazyflie.rotation import lab_to_body
from firmware_model.crazyflie.simulator import Simulator
from firmware_model.crtp import platform
from firmware_model.crtp.battery import Battery
from firmware_model.crtp.commander import PRIORITY_CRTP, LowLevelCommander, Setpoint
from firmware_model.crtp.health import HealthTest, specific_force
from firmware_model.crtp.high_level import IDLE, LANDING, Goal, HighLevelCommander
from firmware_model.crtp.kalman_covariance import KalmanCovariance
from firmware_model.crtp.localization import Localization
from firmware_model.crtp.log import LINK_TIMEOUT_S, LogService
from firmware_model.crtp.memory import MEM_TYPE_TRAJ, MemoryService
from firmware_model.crtp.names import (
    CONTROLLER_IDS,
    CONTROLLER_TYPES,
    ESTIMATOR_KALMAN,
    LEDRING_DEFAULT_EFFECT,
    log_vars,
    param_specs,
)
from firmware_model.crtp.packet import (
    MAX_DATA,
    PORT_CONSOLE,
    PORT_LINK,
    PORT_LOCALIZATION,
    PORT_LOG,
    PORT_MEM,
    PORT_PARAM,
    PORT_PLATFORM,
    PORT_SETPOINT,
    PORT_SETPOINT_GENERIC,
    PORT_SETPOINT_HL,
    PORT_SUPERVISOR,
    Packet,
)
from firmware_model.crtp.param import ParamService
from firmware_model.crtp.supervisor import CRASHED, FREE_FALL, LOCKED, WDT_TIMEOUT_S, WDT_WARNING_S, Supervisor
from firmware_model.crtp.sysload import TaskDump
from firmware_model.px4.geofence import GF_ACTION_DEFAULT, FenceBox, VehicleFence

TICK_S = 0.005  # commander tick, vehicle time
# crtpCommanderHighLevelGetSetpoint runs at RATE_HL_COMMANDER (stabilizer_types.h: 100 Hz): the planner's setpoint
# is evaluated once per 10 ms and held between (a one-frame goTo of 33 ms is three or four samples of its polynomial)
HL_PERIOD_S = 0.01
# supervisor.c's DEBUG_PRINTs on entering a state (module "SUP"; auto-arming builds print no "Ready to fly")
SUPERVISOR_SAYS = {FREE_FALL: "SUP: free falling!", LOCKED: "SUP: Locked, reboot required",
                   CRASHED: "SUP: Crashed, recovery required"}


@dataclass
class LogState:
    """What the log variables read, refreshed every tick (firmware units: m, m/s, deg, V)."""

    est: list[float] = field(default_factory=lambda: [0.0] * 6)
    att: list[float] = field(default_factory=lambda: [0.0] * 3)  # roll, pitch (legacy sign), yaw, deg
    target: list[float] = field(default_factory=lambda: [0.0] * 3)
    thrust: float = 0.0
    vbat: float = 4.2
    pm_state: int = 0
    info: int = 0
    loc: list[float] = field(default_factory=lambda: [0.0] * 6 + [1.0])
    motor: list[float] = field(default_factory=lambda: [0.0] * 4)  # motor.m1..m4, 0..65535
    body_vel: list[float] = field(default_factory=lambda: [0.0] * 3)  # m/s, the estimate's velocity in the body frame
    # controller_pid.c's log group "controller", in its order (names.PID_LOG); statics: they keep their last
    # values while another controller flies
    pid: list[float] = field(default_factory=lambda: [0.0] * 15)
    pos_ctl: list[float] = field(default_factory=lambda: [0.0] * 10)  # posCtl (names.POS_CTL_LOG), statics as pid
    gyro: list[float] = field(default_factory=lambda: [0.0] * 3)  # deg/s, body rates as the controller reads them


def _yaw(q) -> float:
    return math.atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]))


class CrtpVehicle:
    """One emulated Crazyflie 2.1 as its firmware presents itself over CRTP."""

    def __init__(self, params: CrazyflieParams | None = None, controller: str = "pid", mocap: str = "internal",
                 start_pos: tuple[float, float, float] = (0.0, 0.0, 0.0), seed: int = 0,
                 auto_arming: bool = True, fence: FenceBox | None = None, decks: tuple[str, ...] = ()) -> None:
        self.sim = Simulator(params or crazyflie2(), controller, seed=seed)
        self.sim.reset(pos=(start_pos[0], start_pos[1], self.sim.params.ground_z))
        home = (start_pos[0], start_pos[1], self.sim.params.ground_z)
        fence_params = {"GF_ACTION": float(GF_ACTION_DEFAULT), "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}
        self.fence = None if fence is None else VehicleFence(fence, fence_params.__getitem__, home)
        self._accepted: tuple | None = None  # the last target inside the fence
        self._breach: str | None = None  # the breach being held, said once
        self.mocap = mocap
        if mocap == "zenoh":
            self.sim.use_external_estimate(True)
        self._gains = {name: spec.default_gains(self.sim.release).tolist() for name, spec in CONTROLLERS.items()}
        self.supervisor = Supervisor(auto_arming)
        self.high_level = HighLevelCommander()
        self.memory = MemoryService([(MEM_TYPE_TRAJ, self.high_level.memory)])
        self.low = LowLevelCommander()
        self.localization = Localization()
        self.battery = Battery()
        self.log_state = LogState()
        self.en_high_level = 0  # commander.enHighLevel: a plain flag in today's firmware
        self.covariance = KalmanCovariance()
        self.decks = DeckSensors(decks, seed)
        self.ring_effect = LEDRING_DEFAULT_EFFECT
        self.led_bitmask = 0
        self.health = HealthTest()
        self.task_dump = TaskDump()
        self._prev_vel: tuple | None = None  # m/s, the true velocity at the previous tick, while a health test runs
        self._controller_type = CONTROLLER_IDS[controller]
        self.params = ParamService(param_specs(self))
        self.log = LogService(log_vars(self))
        self.console: list[str] = []
        self.last_rx_t: float | None = None
        self._carrot: tuple[list[float], float] | None = None  # velocity modes: moving position target, yaw
        self._carrot_of: Setpoint | None = None
        self._last_tick_t = 0.0
        self._hl_slot = -1  # the 10 ms slot the high-level setpoint was last evaluated in
        self._hl_target: tuple | None = None  # the high-level setpoint held until the next slot
        self.received = 0

    @property
    def t(self) -> float:
        return self.sim.t

    # --- parameters the names module binds ---------------------------------------------------
    def gain(self, controller: str, name: str) -> float:
        return self._gains[controller][_index(controller, name)]

    def set_gain(self, controller: str, name: str, value: float) -> None:
        self._gains[controller][_index(controller, name)] = float(value)
        if controller == self.sim.controller:
            self.sim.set_gain(name, float(value))

    def controller_type(self) -> float:
        return float(self._controller_type)

    def set_controller_type(self, value: float) -> None:
        """stabilizer.controller: switch in flight (fresh controller memory), as controllerInit does."""
        name = CONTROLLER_TYPES.get(int(value))
        if name is None:
            self.say(f"CONTROLLER: type {int(value)} is not modelled, keeping {self.sim.controller}")
            return
        if name != self.sim.controller:
            self.sim.set_controller(name, self._gains[name])
        self._controller_type = CONTROLLER_IDS[name]

    def estimator_type(self) -> float:
        return float(ESTIMATOR_KALMAN)

    def set_estimator_type(self, value: float) -> None:
        """stabilizer.estimator: the emulator has the Kalman stand-in only; any other type is refused."""
        if int(value) != ESTIMATOR_KALMAN:
            self.say(f"ESTIMATOR: type {int(value)} is not modelled, keeping Kalman ({ESTIMATOR_KALMAN})")

    def reset_estimation(self, value: float) -> None:
        """kalman.resetEstimation: a non-zero write re-initialises the filter's covariance."""
        if int(value):
            self.covariance.reset()

    def set_imu_angle(self, name: str, value: float) -> None:
        """imu_sensors.imuPhi/Theta/Psi: the model's IMU is the body frame; any other mounting is refused."""
        if value != 0.0:
            self.say(f"IMU: emulator: {name} {value:g} deg is not modelled, the IMU stays aligned with the body (0)")

    def say(self, text: str) -> None:
        """Queue a console line (port 0), as the firmware's DEBUG_PRINT."""
        self.console.append(text + "\n")

    # --- packets -----------------------------------------------------------------------------
    def handle(self, pk: Packet) -> list[Packet]:
        """Answer one packet received now."""
        t = self.t
        self.last_rx_t = t
        self.received += 1
        port = pk.port
        if port == PORT_LINK:
            return platform.link(pk)
        if port == PORT_PLATFORM:
            return platform.platform(pk, self._arm)
        if port == PORT_MEM:
            return self.memory.handle(pk)
        if port == PORT_PARAM:
            return self.params.handle(pk)
        if port == PORT_LOG:
            return self.log.handle(pk, t)
        if port in (PORT_SETPOINT, PORT_SETPOINT_GENERIC):
            what = self.low.handle(pk, t)
            if what == "setpoint":
                self.high_level.stop()  # commanderSetSetpoint at a priority above the high level's
            elif what not in (None, "relax"):
                self.say(f"CMD: {what} setpoints are not modelled by the emulator; ignored")
            return []
        if port == PORT_SETPOINT_HL:
            return self.high_level.handle(pk, t, self._current_goal())
        if port == PORT_SUPERVISOR:
            return self.supervisor.handle(pk, t, self.log_state.info)
        if port == PORT_LOCALIZATION:
            pose, event = self.localization.handle(pk, t)
            if event == "estop":
                self.supervisor.estop_requested = True
            elif event == "estop_watchdog":
                self.supervisor.handle(Packet(PORT_SUPERVISOR, 1, b"\x04"), t, 0)
            if pose is not None and self.mocap == "zenoh":
                q = None if pose.quat is None else (pose.quat[3], pose.quat[0], pose.quat[1], pose.quat[2])
                self.sim.set_external_estimate(pose.pos, None, t, q)  # (x, y, z, w) on the wire
                self.covariance.update_position()
            return []
        return []

    def _arm(self, do_arm: bool | None) -> tuple[bool, bool]:
        ok = self.supervisor.request_arming(do_arm) if do_arm is not None else False
        return ok, self.supervisor.armed

    def _current_goal(self) -> Goal:
        est = self.sim.estimate()
        return Goal(est.pos, est.vel, (0.0, 0.0, 0.0), _yaw(est.quat))

    # --- the commander tick ------------------------------------------------------------------
    def _low_target(self, sp: Setpoint, est, t: float):
        if sp.kind == "stop":
            return None
        if sp.kind in ("position", "full_state"):
            self._carrot = None
            return sp.pos, sp.vel, sp.acc, sp.yaw
        if self._carrot is None:
            self._carrot = (list(est.pos), _yaw(est.quat))
        carrot, yaw = self._carrot
        vel = sp.vel
        if sp.body_velocity:
            c, s = math.cos(_yaw(est.quat)), math.sin(_yaw(est.quat))
            vel = (c * sp.vel[0] - s * sp.vel[1], s * sp.vel[0] + c * sp.vel[1], 0.0)
        dt = t - self._last_tick_t
        if t - sp.stamp <= WDT_WARNING_S:
            for i in range(3):
                carrot[i] += vel[i] * dt
            yaw += sp.yaw_rate * dt
        if sp.kind == "hover":
            carrot[2] = sp.pos[2]
        self._carrot = (carrot, yaw)
        return tuple(carrot), vel, (0.0, 0.0, 0.0), yaw

    def tick(self) -> list[Packet]:
        """One commander step now; return the packets to send (log data, console)."""
        sim, t = self.sim, self.t
        est = sim.estimate()
        low = self.low.setpoint if self.low.priority == PRIORITY_CRTP else None
        if low is not None:
            target, stamp = self._low_target(low, est, t), low.stamp
        else:
            self._carrot = None
            slot = math.floor(t / HL_PERIOD_S + 1e-9)
            if slot != self._hl_slot:
                self._hl_slot = slot
                goal = self.high_level.goal(t)
                self._hl_target = None if goal is None else (goal.pos, goal.vel, goal.acc, goal.yaw)
            target = self._hl_target
            stamp = t
        target = self._fenced(target, est)
        self._run_services(t)
        if self.health.running:
            target = None  # healthRunTests runs instead of the estimator and controller: the test owns the motors
        age = t - stamp
        q = sim.state().quat
        up_z = 1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2])
        sup = self.supervisor
        seen = len(sup.transitions)
        sup.update(t, age, sim.armed, up_z)
        for _, _, new in sup.transitions[seen:]:
            if new in SUPERVISOR_SAYS:
                self.say(SUPERVISOR_SAYS[new])
        self.high_level.blocked = sup.locked
        if target is None or not sup.motors_allowed or age > WDT_TIMEOUT_S:
            if sim.armed:
                sim.disarm()
        else:
            if not sim.armed:
                sim.arm()
            sim.set_setpoint(target[0], target[1], target[2], target[3], stamp=stamp)
        self._refresh_log(t, est, target)
        self._last_tick_t = t
        link_up = self.last_rx_t is not None and t - self.last_rx_t < LINK_TIMEOUT_S
        return self.log.tick(t, link_up) + self._console_packets()

    def _run_services(self, t: float) -> None:
        """The firmware's side services at one tick: the health tests' start and steps, the task dump."""
        h, ls = self.health, self.log_state
        for line in h.poll(t, bool((ls.info >> 4) & 1), ls.vbat) + self.task_dump.poll():
            self.say(line)
        if not h.running:
            self._prev_vel = None
            return
        true = self.sim.state()
        prev = true.vel if self._prev_vel is None else self._prev_vel
        acc = specific_force(prev, true.vel, true.quat, t - self._last_tick_t, self.sim.params.g)
        self._prev_vel = true.vel
        for line in h.step(t, acc, ls.vbat):
            self.say(line)

    def _test_load(self, t: float) -> float:
        """Return the thrust fraction (0..1 of four motors' ceiling) the running health test's motors draw."""
        p = self.sim.params
        cmd = self.health.motors(t)
        return sum(p.motor_thrust_at(p.battery_voltage * c / 65535.0) for c in cmd) / (4.0 * p.max_thrust_per_motor)

    def _fenced(self, target, est):
        """Return ``target`` if inside the fence, else the last accepted one (where it stands, if none)."""
        if self.fence is None or target is None:
            return target
        why = self.fence.breach(tuple(target[0]))
        if why is None:
            self._accepted, self._breach = target, None
            return target
        if self._breach is None:
            self.say(f"GEOFENCE: target refused: {why}; holding")
        self._breach = why
        if self._accepted is None:
            self._accepted = (tuple(est.pos), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), _yaw(est.quat))
        return self._accepted

    def _refresh_log(self, t: float, est, target) -> None:
        ls, q = self.log_state, est.quat
        ls.est[:] = list(est.pos) + list(est.vel)
        ls.body_vel[:] = lab_to_body(q, est.vel)
        ls.motor[:] = self.health.motors(t) if self.health.running else self.sim.motor_ratios()
        ls.gyro[:] = [math.degrees(w) for w in est.omega]
        if self.sim.controller == "pid":
            self._refresh_pid_log(est)
        self.covariance.advance(t - self._last_tick_t)
        if self.mocap != "zenoh":
            self.covariance.update_position()  # the internal estimate stands for mocap at every tick
        if self.decks.decks:
            true = self.sim.state()
            self.decks.step(t, true.pos, true.vel, true.quat, true.omega, self.sim.params.ground_z)
        roll = math.atan2(2.0 * (q[2] * q[3] + q[0] * q[1]), q[0] ** 2 - q[1] ** 2 - q[2] ** 2 + q[3] ** 2)
        pitch = math.asin(max(-1.0, min(1.0, -2.0 * (q[1] * q[3] - q[0] * q[2]))))
        ls.att[:] = [math.degrees(roll), -math.degrees(pitch), math.degrees(_yaw(q))]  # kalman_core.c: legacy pitch
        frac = sum(est.motor_thrust) / (4.0 * self.sim.params.max_thrust_per_motor)
        if self.health.running:
            frac = self._test_load(t)
        self.battery.step(t - self._last_tick_t, frac)
        ls.thrust, ls.vbat, ls.pm_state = frac * 65535.0, self.battery.voltage(frac), self.battery.state(frac)
        if target is not None:
            ls.target[:] = list(target[0])
        hl = self.high_level
        ls.info = self.supervisor.bitfield(hl.state != IDLE, hl.finished, False)
        loc = self.localization.last
        if loc is not None:
            ls.loc[:] = list(loc.pos) + (list(loc.quat) if loc.quat else ls.loc[3:])

    def _refresh_pid_log(self, est) -> None:
        """controller_pid.c's "controller" group: control_t, the gyro as it reads it, the specific force along
        the body z axis in g (from the rotor thrust; 1 g on the floor), actuatorThrust, attitude and rate
        desired (deg, deg/s)."""
        thrust, roll, pitch, yaw = self.sim.control_output()
        s = self.sim.controller_memory()
        w = est.omega
        p = self.sim.params
        accz = 1.0 if est.landed else sum(est.motor_thrust) / (p.mass * p.g)
        self.log_state.pid[:] = [thrust, roll, pitch, yaw, w[0], -w[1], w[2], accz, float(s[pid.S_THRUST]),
                                 float(s[pid.S_ATT_R]), float(s[pid.S_ATT_P]), float(s[pid.S_ATT_Y]),
                                 float(s[pid.S_RATE_R]), float(s[pid.S_RATE_P]), float(s[pid.S_RATE_Y])]
        self.log_state.pos_ctl[:] = s[pid.S_DES_X:pid.S_BODY_VY + 1].tolist()

    def _console_packets(self) -> list[Packet]:
        out = []
        for line in self.console:
            raw = line.encode("ascii", "replace")
            out += [Packet(PORT_CONSOLE, 0, raw[i:i + MAX_DATA]) for i in range(0, len(raw), MAX_DATA)]
        self.console.clear()
        return out

    @property
    def landing(self) -> bool:
        return self.high_level.state == LANDING


def _index(controller: str, name: str) -> int:
    for i, g in enumerate(CONTROLLERS[controller].gains):
        if g.name == name:
            return i
    raise KeyError(f"{controller} has no gain {name}")
