"""The emulated Crazyflie: ``Simulator`` (step by step, for the MAVLink vehicle) and ``simulate_track`` (batch).

Both drive the same compiled loop (kernel.py) over flat float64 arrays; the
Python layer only validates input and packs results into frozen objects.
Frames: z-up lab frame (x forward, y left), SI units, quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from firmware_model.crazyflie.commander import (
    K_ARMED,
    K_HAVE_SP,
    K_SIZE,
    K_TICK,
    K_USE_EXT,
    K_VBAT,
    MODE_STOP,
    SP_AX,
    SP_MODE,
    SP_SIZE,
    SP_STAMP,
    SP_VX,
    SP_X,
    SP_YAW,
)
from firmware_model.crazyflie.controllers import get_controller
from firmware_model.crazyflie.dynamics import X_LANDED, X_PX, X_QW, X_QZ, X_R1, X_SIZE, X_VX, X_WX
from firmware_model.crazyflie.estimate import (
    E_PX,
    E_QW,
    E_SIZE,
    E_VX,
    E_WX,
    EM_ACC_NOISE,
    EM_DROPOUT,
    EM_GYRO_NOISE,
    EM_MODEL,
    EM_POS_NOISE,
    EM_POSE_MEASURED_FIRST,
    EM_VEL_NOISE,
    EXT_HAVE,
    EXT_HAVE_Q,
    EXT_NEW,
    EXT_PX,
    EXT_Q,
    EXT_SIZE,
    EXT_T,
    EXT_VX,
    EXTERNAL_TIMEOUT_S,
    EstimateModel,
    estimate_init,
    seed_noise,
)
from firmware_model.crazyflie.kalman import MODEL_KALMAN, kalman_init, kalman_state
from firmware_model.crazyflie.kernel import ST_HI, ST_LO, ST_MIN_COS_TILT, ST_SAT_TICKS, ST_SIZE
from firmware_model.crazyflie.mixer import CTL_PITCH, CTL_ROLL, CTL_SIZE, CTL_THRUST, CTL_YAW, PWM_SIZE
from firmware_model.crazyflie.params import CrazyflieParams, crazyflie2
from firmware_model.crazyflie.release import release
from trajectories.errors import FlightAborted, InputError

# m: a replay starts this close to its first setpoint (not 2 mm: mellinger's slow z integrator leaves
# a bias there that costs feedforward 3.5x in z MSE on held postures, S9-T2)
SETTLE_TOL_M = 0.0005
SETTLE_SPEED = 0.005  # m/s: ... and this slow
SETTLE_MAX_S = 120.0  # s of extra settling at most (mellinger's z integrator needs ~35 s to close the last 2 mm)

DT = 0.001  # s, physics and main loop at 1 kHz (stabilizer_types.h RATE_MAIN_LOOP)


@dataclass(frozen=True)
class VehicleState:
    """A snapshot of the vehicle (true state, or what the controller sees)."""

    t: float  # s, physics time
    pos: tuple[float, float, float]  # m, lab frame z up
    vel: tuple[float, float, float]  # m/s, lab frame
    quat: tuple[float, float, float, float]  # (w, x, y, z), body -> lab
    omega: tuple[float, float, float]  # rad/s, body frame
    motor_thrust: tuple[float, float, float, float]  # N, M1..M4
    landed: bool  # resting on the floor


@dataclass(frozen=True)
class TrackResult:
    """The result of ``simulate_track``."""

    t: np.ndarray  # (N,) s, the setpoint times as given
    pos: np.ndarray  # (N, 3) m, true position when setpoint k is applied
    steps: int  # physics ticks simulated (settling included)
    wall_s: float  # s, wall time of the compiled run
    saturated_ticks: int = 0  # track ticks (settling excluded) with a motor at the PWM cap while running
    pos_min: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, lowest true position per axis over the track
    pos_max: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, highest true position per axis over the track
    max_tilt_deg: float = 0.0  # deg, largest tilt of the body z axis from vertical over the track


def _vec(v: Sequence[float] | None, n: int, what: str) -> tuple[float, ...]:
    try:
        out = tuple([float(c) for c in v])  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected {n} numbers, got {v!r}") from None
    if len(out) != n or not all(math.isfinite(c) for c in out):
        raise InputError(f"{what}: expected {n} finite numbers, got {v!r}")
    return out


def _num(v: float, what: str) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected a number, got {v!r}") from None
    if not math.isfinite(f):
        raise InputError(f"{what}: expected a finite number, got {v!r}")
    return f


class Simulator:
    """One emulated Crazyflie 2.x: dynamics at 1 kHz, a firmware controller, commander watchdog, estimate model.

    Typical use (the MAVLink vehicle)::

        sim = Simulator(crazyflie2(), "mellinger")
        sim.reset(pos=(0, 0, 0))          # on the floor, disarmed
        sim.arm()
        while flying:
            sim.set_setpoint((0, 0, 1.0))   # stream: the watchdog acts after 0.5 s / 2 s
            sim.step(10)                    # 10 ms of physics in one compiled call
            st = sim.state()
    """

    def __init__(self, params: CrazyflieParams | None = None, controller: str = "pid",
                 estimate: EstimateModel | None = None, seed: int = 0) -> None:
        self.params = params if params is not None else crazyflie2()
        self.controller = controller
        self._spec = get_controller(controller, where="controller")
        self.estimate_model = estimate if estimate is not None else EstimateModel()
        self.dt = DT
        self._seed = int(seed)
        self._p = self.params.to_array()
        self.release = release(self.params.firmware)
        self._g = self._spec.gain_array(self.release)
        self._em = self.estimate_model.to_array(DT)
        self._em[EM_POSE_MEASURED_FIRST] = 1.0 if self.release.pose_residual_measured_first else 0.0
        self._link_ticks = int(round(self.estimate_model.link_latency_s / DT))
        self._pending: deque = deque()  # (tick it takes effect, setpoint row), the link latency's queue
        self._x = np.zeros(X_SIZE)
        self._sp = np.zeros(SP_SIZE)
        self._spe = np.zeros(SP_SIZE)
        self._k = np.zeros(K_SIZE)
        self._ebuf = self.estimate_model.buffer(DT)
        self._ext = np.zeros(EXT_SIZE)
        self._est = np.zeros(E_SIZE)
        self._s = np.zeros(self._spec.state_size)
        self._ctl = np.zeros(CTL_SIZE)
        self._pwm = np.zeros(PWM_SIZE)
        self._fcmd = np.zeros(4)
        self._kf = kalman_state()
        # The kernel's view (kernel.py): the same arrays, in place, as one tuple.
        self._arrays = (self._x, self._p, self._sp, self._spe, self._k, self._em, self._ebuf, self._ext,
                        self._est, self._g, self._s, self._ctl, self._pwm, self._fcmd, self._kf)
        self.reset()

    # --- lifecycle ------------------------------------------------------------------------------
    def reset(self, pos: Sequence[float] = (0.0, 0.0, 0.0), yaw: float = 0.0, flying: bool = False) -> None:
        """Restart at ``pos`` (m, lab z up) with yaw ``yaw`` (rad); the clock restarts at 0.

        ``flying=False``: motors off, disarmed, no setpoint (on the floor when ``pos`` z is
        the floor height; above it the vehicle falls). ``flying=True``: armed, rotors at
        hover speed, the setpoint ``pos`` stamped at t = 0 (stream new ones: the watchdog
        levels out after 0.5 s without), controller memory fresh (integrators empty).
        """
        px, py, pz = _vec(pos, 3, "reset pos")
        yaw = _num(yaw, "reset yaw")
        ground = self.params.ground_z
        x = self._x
        x[:] = 0.0
        x[X_PX], x[X_PX + 1], x[X_PX + 2] = px, py, max(pz, ground)
        x[X_QW], x[X_QZ] = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
        if flying:
            hover_w = math.sqrt(self.params.mass * self.params.g / 4.0 / self.params.k_f)
            x[X_R1:X_R1 + 4] = hover_w
        x[X_LANDED] = 1.0 if x[X_PX + 2] <= ground else 0.0
        self._k[:] = 0.0
        self._k[K_ARMED] = 1.0 if flying else 0.0
        self._k[K_HAVE_SP] = 1.0 if flying else 0.0
        # batteryCompensation's filter starts at 4.2 V at boot and has long converged by take-off.
        self._k[K_VBAT] = self.params.battery_voltage
        self._sp[:] = 0.0
        self._sp[SP_X], self._sp[SP_X + 1], self._sp[SP_X + 2] = px, py, x[X_PX + 2]
        self._sp[SP_YAW] = yaw
        self._pending.clear()
        self._ebuf[:] = 0.0
        self._ext[:] = 0.0
        self._ctl[:] = 0.0
        self._pwm[:] = 0.0
        seed_noise(self._seed)
        estimate_init(x, self._est)
        if self._em[EM_MODEL] == MODEL_KALMAN:
            kalman_init(self._kf, x, flying, 0.0)
        self._spec.reset(self._g, self._s, self._est)

    def take_over(self, old: "Simulator") -> None:
        """Continue ``old``'s flight with this simulator's controller: state, setpoint, clock and estimate carried over.

        The new controller starts with fresh memory (integrators empty), as the
        firmware's controllerInit when stabilizer.controller changes in flight.
        """
        for mine, theirs in ((self._x, old._x), (self._sp, old._sp), (self._spe, old._spe), (self._k, old._k),
                             (self._ebuf, old._ebuf), (self._ext, old._ext), (self._est, old._est),
                             (self._ctl, old._ctl), (self._pwm, old._pwm), (self._fcmd, old._fcmd),
                             (self._kf, old._kf)):
            mine[:] = theirs
        self._spec.reset(self._g, self._s, self._est)

    @property
    def t(self) -> float:
        """Physics time (s)."""
        return self._k[K_TICK] * DT

    @property
    def armed(self) -> bool:
        """True while the motors may run (the watchdog's 2 s shutdown disarms)."""
        return bool(self._k[K_ARMED])

    def arm(self) -> None:
        """Arm; the motors start with the next setpoint."""
        self._k[K_ARMED] = 1.0

    def disarm(self) -> None:
        """Disarm: motors stop now."""
        self._k[K_ARMED] = 0.0
        self._k[K_HAVE_SP] = 0.0

    # --- inputs ---------------------------------------------------------------------------------
    def set_setpoint(self, pos: Sequence[float], vel: Sequence[float] | None = None,
                     acc: Sequence[float] | None = None, yaw: float = 0.0, stamp: float | None = None) -> None:
        """Give a position setpoint (lab z up: m, m/s, m/s^2, rad), stamped now; vel/acc None = no feedforward.

        ``stamp`` (s, physics time) overrides "now": the watchdog ages the setpoint from then (the CRTP
        face re-targets a velocity setpoint every tick but keeps its packet's age).
        """
        row = (_vec(pos, 3, "setpoint pos"), (0.0, 0.0, 0.0) if vel is None else _vec(vel, 3, "setpoint vel"),
               (0.0, 0.0, 0.0) if acc is None else _vec(acc, 3, "setpoint acc"), _num(yaw, "setpoint yaw"),
               None if stamp is None else _num(stamp, "setpoint stamp"))
        if self._link_ticks == 0:
            self._apply_setpoint(row)
        else:  # the link latency: it takes effect that many ticks from now (step() applies it)
            self._pending.append((int(self._k[K_TICK]) + self._link_ticks, row))

    def _apply_setpoint(self, row) -> None:
        sp = self._sp
        sp[SP_X:SP_X + 3], sp[SP_VX:SP_VX + 3], sp[SP_AX:SP_AX + 3] = row[0], row[1], row[2]
        sp[SP_YAW] = row[3]
        sp[SP_STAMP] = self.t if row[4] is None else row[4]
        if self._k[K_ARMED] != 0.0:
            self._k[K_HAVE_SP] = 1.0

    def set_external_estimate(self, pos: Sequence[float], vel: Sequence[float] | None = None,
                              t: float | None = None, quat: Sequence[float] | None = None) -> None:
        """Store an external position/velocity estimate (lab frame, m, m/s) received at ``t`` (s, default now).

        ``quat`` (w, x, y, z), if the pose carried one (CRTP extpose): ``[estimate] model = "kalman"``
        fuses it as mm_pose.c does; the direct model ignores it.

        ``vel=None`` (VISION_POSITION_ESTIMATE carries no velocity): the velocity is the
        finite difference to the previous external position, as a minimal stand-in for
        the onboard Kalman filter; zero for the first sample. Until the next pose, the
        kernel dead-reckons from this one (``firmware_model.crazyflie.estimate``).
        """
        p3 = _vec(pos, 3, "external estimate pos")
        stamp = self.t if t is None else _num(t, "external estimate t")
        if vel is not None:
            v3 = _vec(vel, 3, "external estimate vel")
        elif self._ext[EXT_HAVE] and stamp - self._ext[EXT_T] > 1e-4:
            dt = stamp - self._ext[EXT_T]
            v3 = tuple((p3[i] - self._ext[EXT_PX + i]) / dt for i in range(3))
        else:
            v3 = (0.0, 0.0, 0.0)
        for i in range(3):
            self._ext[EXT_PX + i], self._ext[EXT_VX + i] = p3[i], v3[i]
        self._ext[EXT_T] = stamp
        self._ext[EXT_HAVE] = 1.0
        self._ext[EXT_NEW] = 1.0
        self._ext[EXT_HAVE_Q] = 0.0
        if quat is not None:
            q4 = _vec(quat, 4, "external estimate quat")
            n = math.sqrt(sum(c * c for c in q4))
            if n > 0.0:
                self._ext[EXT_Q:EXT_Q + 4] = [c / n for c in q4]
                self._ext[EXT_HAVE_Q] = 1.0

    def use_external_estimate(self, on: bool) -> None:
        """Let the controllers see the external estimate (True) or the internal estimate model (False)."""
        self._k[K_USE_EXT] = 1.0 if on else 0.0

    @property
    def estimate_valid(self) -> bool:
        """False when the external estimate is in use and none arrived in the last 0.5 s (or ever)."""
        if self._k[K_USE_EXT] == 0.0:
            return True
        return bool(self._ext[EXT_HAVE]) and self.t - self._ext[EXT_T] <= EXTERNAL_TIMEOUT_S

    # --- stepping -------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics ticks (1 ms each) in one compiled call."""
        if n <= 0:
            return
        end = int(self._k[K_TICK]) + int(n)
        while self._pending and self._pending[0][0] < end:
            due, row = self._pending.popleft()
            ahead = due - int(self._k[K_TICK])
            if ahead > 0:
                self._spec.run_ticks(ahead, DT, self._arrays)
            self._apply_setpoint(row)
        left = end - int(self._k[K_TICK])
        if left > 0:
            self._spec.run_ticks(left, DT, self._arrays)

    # --- outputs --------------------------------------------------------------------------------
    def _motor_thrust(self) -> tuple[float, float, float, float]:
        w = self._x[X_R1:X_R1 + 4]
        return tuple(float(self.params.k_f * wi * wi) for wi in w)  # type: ignore[return-value]

    def control_output(self) -> tuple[float, float, float, float]:
        """Return the controller's last control_t in legacy mode: thrust, roll, pitch, yaw (firmware units)."""
        c = self._ctl
        return float(c[CTL_THRUST]), float(c[CTL_ROLL]), float(c[CTL_PITCH]), float(c[CTL_YAW])

    def controller_memory(self) -> np.ndarray:
        """Return (a copy of) the controller's state array, laid out by its module (e.g. controllers.pid S_*)."""
        return self._s.copy()

    def motor_ratios(self) -> tuple[float, float, float, float]:
        """Return the four motor commands M1..M4 as the firmware logs them (motor.m1..m4: 0..65535); 0 while the
        motors are stopped (motorsStop sets each ratio to 0), where the kernel leaves its last mixer output."""
        if not self._k[K_ARMED] or self._spe[SP_MODE] == MODE_STOP:
            return 0.0, 0.0, 0.0, 0.0
        return tuple(self._pwm[0:4].tolist())

    def state(self) -> VehicleState:
        """Return the true state now."""
        x = self._x
        return VehicleState(self.t, tuple(x[X_PX:X_PX + 3].tolist()), tuple(x[X_VX:X_VX + 3].tolist()),
                            tuple(x[X_QW:X_QW + 4].tolist()), tuple(x[X_WX:X_WX + 3].tolist()),
                            self._motor_thrust(), bool(x[X_LANDED]))

    def estimate(self) -> VehicleState:
        """Return the state as the controller last saw it (position/velocity through the estimate model)."""
        e = self._est
        return VehicleState(self.t, tuple(e[E_PX:E_PX + 3].tolist()), tuple(e[E_VX:E_VX + 3].tolist()),
                            tuple(e[E_QW:E_QW + 4].tolist()), tuple(e[E_WX:E_WX + 3].tolist()),
                            self._motor_thrust(), bool(self._x[X_LANDED]))

    def set_controller(self, controller: str, gains: Sequence[float] | None = None) -> None:
        """Switch the controller now, in flight: physics, estimate and setpoint carry on; the new controller
        starts with fresh memory (crazyflie-firmware controllerInit on a ``stabilizer.controller`` change)."""
        spec = get_controller(controller, where="controller")
        g = spec.default_gains(self.release) if gains is None else np.asarray(gains, dtype=np.float64)
        if g.shape != (len(spec.gains),):
            raise InputError(f"controller {controller}: expected {len(spec.gains)} gains, got {g.shape}")
        g = spec.gain_array(self.release, g)
        self.controller, self._spec, self._g, self._s = controller, spec, g, np.zeros(spec.state_size)
        self._arrays = self._arrays[:9] + (self._g, self._s) + self._arrays[11:]
        spec.reset(self._g, self._s, self._est)

    # --- gains (MAVLink parameters) ---------------------------------------------------------------
    def gains(self) -> dict[str, float]:
        """Return the active controller's gains by name (<= 16 characters, PX4-param style)."""
        n = len(self._spec.gains)  # the release's law flags follow the gains
        return {gn.name: float(v) for gn, v in zip(self._spec.gains, self._g[:n], strict=True)}

    def set_gain(self, name: str, value: float) -> None:
        """Set one gain of the active controller; InputError on an unknown name or a non-finite value."""
        for i, gn in enumerate(self._spec.gains):
            if gn.name == name:
                v = float(value)
                if not math.isfinite(v):
                    raise InputError(f"gain {name}: must be finite, got {value!r}")
                self._g[i] = v
                return
        raise InputError(f"gain {name}: unknown for controller {self.controller!r}")


def _rows(a: object, n: int, what: str) -> np.ndarray:
    arr = np.array(a, dtype=np.float64, order="C")  # a writable copy: see simulate_track
    if arr.shape != (n, 3):
        raise InputError(f"{what}: expected shape ({n}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what}: values must be finite")
    return arr


def simulate_track(params: CrazyflieParams | None, controller: str, t: np.ndarray, pos: np.ndarray,
                   vel: np.ndarray | None = None, acc: np.ndarray | None = None,
                   estimate: EstimateModel | None = None, settle_s: float = 2.0, seed: int = 0,
                   gains: Mapping[str, float] | None = None,
                   settle_tol_m: float | None = SETTLE_TOL_M) -> TrackResult:
    """Return the true positions of a vehicle flying setpoints ``pos`` (N, 3) at times ``t`` (N,), in one compiled call.

    The vehicle starts hovering at ``pos[0]``, settles ``settle_s`` s there, and
    then (``settle_tol_m`` not None) until it is within ``settle_tol_m`` of it and
    slower than ``SETTLE_SPEED`` (at most ``SETTLE_MAX_S`` more, so a replay starts
    without a bias: after 2 s pid is still about 12 mm low, mellinger 7 mm;
    settling costs milliseconds of compiled time), then
    setpoint k (with ``vel``/``acc`` rows as feedforward if given) is applied at
    ``t[k] - t[0]`` and held until the next. A non-finite state (a numerical blow-up
    from absurd overrides) raises FlightAborted rather than returning NaN positions.
    ``gains`` (gain name -> value, ``Simulator.set_gain`` names) replaces the controller's defaults.
    """
    # Writable C-order copies, whatever the caller holds: numba compiles (or loads) the loop once per argument
    # type, and a read-only array (the guard's paths are) is another type, one more load in every worker.
    ts = np.array(t, dtype=np.float64, order="C")
    if ts.ndim != 1 or ts.shape[0] < 1 or not np.all(np.isfinite(ts)):
        raise InputError("simulate_track t: expected a non-empty 1-D array of finite times")
    if ts.shape[0] > 1 and not np.all(np.diff(ts) > 0.0):
        raise InputError("simulate_track t: must be strictly increasing")
    n = ts.shape[0]
    p3 = _rows(pos, n, "simulate_track pos")
    use_ff = vel is not None or acc is not None
    v3 = _rows(vel, n, "simulate_track vel") if vel is not None else np.zeros((n, 3))
    a3 = _rows(acc, n, "simulate_track acc") if acc is not None else np.zeros((n, 3))
    if not (math.isfinite(settle_s) and settle_s >= 0.0):
        raise InputError(f"simulate_track settle_s: must be >= 0, got {settle_s!r}")
    sim = Simulator(params, controller, estimate, seed)
    for name, value in (gains or {}).items():
        sim.set_gain(name, value)
    sim.reset(pos=tuple(p3[0]), flying=True)
    out = np.zeros((n, 3))
    st = np.zeros(ST_SIZE)
    start = time.perf_counter()
    settle_ticks = int(round(settle_s / DT))
    pre = 0
    if settle_tol_m is not None and settle_ticks > 0:
        pre, settle_ticks = settle(sim, tuple(p3[0]), settle_ticks, float(settle_tol_m)), 0
    lat_ticks = int(round(sim.estimate_model.link_latency_s / DT))
    steps = pre + sim._spec.run_track(settle_ticks, ts, p3, v3, a3, use_ff, lat_ticks, DT, sim._arrays, out, st)
    wall = time.perf_counter() - start
    if not np.all(np.isfinite(out)):
        k = int(np.argmax(~np.all(np.isfinite(out), axis=1)))
        raise FlightAborted(f"simulate_track: the simulated vehicle diverged at setpoint {k} "
                            f"(t = {ts[k] - ts[0]:.3f} s, non-finite state) with controller {controller!r}")
    if not math.isfinite(st[ST_LO]):  # a one-row track flies no tick after settling
        st[ST_LO:ST_LO + 3] = st[ST_HI:ST_HI + 3] = out[0]
    tilt = math.degrees(math.acos(min(1.0, max(-1.0, float(st[ST_MIN_COS_TILT])))))
    return TrackResult(t=ts, pos=out, steps=int(steps), wall_s=wall, saturated_ticks=int(st[ST_SAT_TICKS]),
                       pos_min=tuple(st[ST_LO:ST_LO + 3].tolist()), pos_max=tuple(st[ST_HI:ST_HI + 3].tolist()),
                       max_tilt_deg=tilt)


# -- Settling before a replay: hover on the first setpoint until the vehicle is there and still (``settle``).
#
# `simulate_track` starts every track from a settled hover (after a fixed 2 s,
# pid is still about 12 mm low and mellinger 7 mm, a bias the scores would
# carry). Settling is a pure function of the simulator's arrays and the
# `simulate_track` starts every track from a settled hover (issue 12: after a
# fixed 2 s, pid was still 12 mm low and mellinger 7 mm, a bias the scores
# would carry). Settling is a pure function of the simulator's arrays and the
# settle's arguments, and the trials of a campaign or of one `hil tune`
# evaluation all settle on the same placement origin with the same gains; so
# the settled arrays are remembered per process and copied back, bit for bit,
# instead of flying the same hover again (pid settles about as many ticks as a
# 15 s window, mellinger several times more).

_SETTLE_CHUNK = 100  # ticks between checks


_SETTLED: OrderedDict[tuple, tuple[tuple[np.ndarray, ...], int]] = OrderedDict()
_SETTLED_MAX = 32  # settled states kept per process (a tuning batch needs one per gain set)


def _key(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> tuple | None:
    """Return what a settle from ``sim``'s present state depends on, or None when it draws random numbers.

    The settle is a pure function of the simulator's arrays (state, parameters,
    gains, estimate model), its controller, link latency and the settle's
    arguments; only the estimate noise and dropout draw from numba's generator,
    whose state a copy of the arrays would not carry, so those settles are not
    reused.
    """
    em = sim._em
    if em[EM_POS_NOISE] != 0.0 or em[EM_VEL_NOISE] != 0.0 or em[EM_DROPOUT] != 0.0:
        return None
    if em[EM_MODEL] == MODEL_KALMAN and (em[EM_ACC_NOISE] != 0.0 or em[EM_GYRO_NOISE] != 0.0):
        return None
    return (sim.controller, sim._link_ticks, np.asarray(start, dtype=np.float64).tobytes(), int(min_ticks),
            float(tol).hex(), tuple((a.shape, a.tobytes()) for a in sim._arrays))


def settle(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> int:
    """Hover ``sim`` on ``start`` for ``min_ticks``, then until settled within ``tol``; return the ticks run.

    From arrays settled before (the same state, parameters, gains and
    arguments), the remembered result is copied into ``sim`` instead.
    """
    key = _key(sim, start, min_ticks, tol)
    got = _SETTLED.get(key) if key is not None else None
    if key is not None and got is not None:
        _SETTLED.move_to_end(key)
        arrays, ticks = got
        for mine, settled in zip(sim._arrays, arrays, strict=True):
            mine[...] = settled
        return ticks
    ticks = _fly(sim, start, min_ticks, tol)
    if key is not None:
        _SETTLED[key] = (tuple(a.copy() for a in sim._arrays), ticks)
        while len(_SETTLED) > _SETTLED_MAX:
            _SETTLED.popitem(last=False)
    return ticks


def _fly(sim: Simulator, start: tuple[float, float, float], min_ticks: int, tol: float) -> int:
    ticks = 0
    limit = min_ticks + int(round(SETTLE_MAX_S / sim.dt))
    while ticks < limit:
        sim.set_setpoint(start)
        sim.step(_SETTLE_CHUNK)
        ticks += _SETTLE_CHUNK
        if ticks < min_ticks:
            continue
        x = sim._x
        d = math.sqrt(sum((x[X_PX + i] - start[i]) ** 2 for i in range(3)))
        v = math.sqrt(sum(x[X_VX + i] ** 2 for i in range(3)))
        if d <= tol and v <= SETTLE_SPEED:
            break
    return ticks
