"""The flight stack under the PX4-like vehicle core: a protocol, and today's implementation (the emulated Crazyflie).

``VehicleCore`` (``firmware_model.px4.core``) owns PX4's behaviour: commander,
modes, failsafes, parameters. What actually flies is a ``FlightStack``. The
core talks to it only through this protocol, so a second implementation (a
real Crazyflie reached through cflib: the gateway) plugs in without editing
the core.

FlightStack protocol (all positions z-up lab frame: m, m/s, m/s^2, rad;
times vehicle seconds since boot):

- ``t`` (property, s): the stack's clock, vehicle time. Continuous across a
  controller switch.
- ``advance_to(t)``: run the stack up to vehicle time ``t`` (s). The emulated
  stack steps its 1 kHz physics (``t`` is a whole number of ms); a real
  vehicle flies on its own and may only take note of ``t``.
- ``estimate()`` -> ``VehicleState``: what the flight controller believes
  (pos, vel, quat w-x-y-z body->lab, omega body rad/s, motor_thrust N,
  landed), the state telemetry reports. ``estimate_valid`` (property): False
  while an external estimate is in use and stale.
- ``truth()`` -> ``VehicleState``: the true state (the emulator's physics;
  a real vehicle returns its estimate). For the truth log and virtual mocap.
- ``set_setpoint(pos, vel, acc, yaw)``: the target to track now; vel/acc
  None = no feedforward.
- ``armed`` (property), ``arm()``, ``disarm()``: motors allowed / stopped now.
- ``takeoff(z)``, ``land()``: the core's commander entered TAKEOFF (to lab
  height ``z``, m) or LAND. The core keeps streaming setpoints through both;
  a stack with its own takeoff/landing logic may use these, the emulated one
  has nothing to do.
- ``parameters()`` -> ``dict[name, value]``: every tunable of the stack (the
  gains of every controller, firmware names); ``get_param(name)``,
  ``set_param(name, value)`` (InputError on an unknown name or a bad value).
  A gain of a controller not flying is stored and applied when it flies.
- ``controllers`` (tuple of names), ``controller`` (the active one),
  ``switch_controller(name)``: only while disarmed (the core checks).
- ``use_external_estimate(on)``, ``set_external_estimate(pos, vel)``: feed
  mocap (ODOMETRY) to the stack's estimator instead of its own.
"""

from __future__ import annotations

from typing import Protocol, Sequence

from firmware_model.crazyflie.controllers import CONTROLLERS
from firmware_model.crazyflie.estimate import EstimateModel
from firmware_model.crazyflie.params import CrazyflieParams
from firmware_model.crazyflie.simulator import Simulator, VehicleState
from firmware_model.px4.params import gain_range
from firmware_model.wire.frames import Vec3, yaw_of_quat
from trajectories.errors import InputError

TICK_HZ = 1000  # the emulated stack's physics rate (Simulator.dt = 1 ms)


class FlightStack(Protocol):
    """What the PX4-like core flies (see the module docstring for units and meaning)."""

    controllers: tuple[str, ...]

    @property
    def t(self) -> float: ...
    @property
    def controller(self) -> str: ...
    @property
    def armed(self) -> bool: ...
    @property
    def estimate_valid(self) -> bool: ...
    def advance_to(self, t: float) -> None: ...
    def estimate(self) -> VehicleState: ...
    def truth(self) -> VehicleState: ...
    def set_setpoint(self, pos: Sequence[float], vel: Sequence[float] | None, acc: Sequence[float] | None,
                     yaw: float) -> None: ...
    def arm(self) -> None: ...
    def disarm(self) -> None: ...
    def takeoff(self, z: float) -> None: ...
    def land(self) -> None: ...
    def parameters(self) -> dict[str, float]: ...
    def get_param(self, name: str) -> float: ...
    def set_param(self, name: str, value: float) -> None: ...
    def switch_controller(self, name: str) -> None: ...
    def use_external_estimate(self, on: bool) -> None: ...
    def set_external_estimate(self, pos: Sequence[float], vel: Sequence[float] | None) -> None: ...


class EmulatedCrazyflie:
    """The emulated Crazyflie 2.x (``crazyflie.simulator.Simulator``) as a ``FlightStack``."""

    controllers = tuple(CONTROLLERS)

    def __init__(self, params: CrazyflieParams, controller: str, home: Vec3, *, seed: int = 0,
                 external_estimate: bool = False, estimate: EstimateModel | None = None) -> None:
        self._params = params
        self._estimate = estimate
        self._seed = seed
        self._external = external_estimate
        self.sim = self._make_sim(controller)
        self._make_sim(controller).step(1)  # compile (or load) the kernel now, not in the first cycle
        self._t_offset = 0.0
        self.sim.reset(pos=home)
        self.sim.use_external_estimate(external_estimate)
        # every controller's gains are parameters, so switching CF_CONTROLLER never changes the list
        self._gains = {name: spec.default_gains(self.sim.release).tolist() for name, spec in CONTROLLERS.items()}
        # gain name -> (controller, index): names are unique across controllers (the registry checks)
        self._where = {gain.name: (cname, i)
                       for cname, spec in CONTROLLERS.items() for i, gain in enumerate(spec.gains)}

    def _make_sim(self, controller: str) -> Simulator:
        return Simulator(self._params, controller, self._estimate, seed=self._seed)

    # --- clock and state ----------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Return vehicle time (s since boot), continuous across controller switches."""
        return self._t_offset + self.sim.t

    @property
    def controller(self) -> str:
        """Return the flying controller's name."""
        return self.sim.controller

    @property
    def armed(self) -> bool:
        """Return True while the motors may run."""
        return self.sim.armed

    @property
    def battery_v(self) -> float:
        """Return the supply voltage (V) the flight model drives its motors with: ``[vehicle] battery_voltage``.

        The model holds it constant (no discharge, no sag under load), so SYS_STATUS says what the motors get,
        not a charge: its battery_remaining stays "not estimated" (-1).
        """
        return self._params.battery_voltage

    @property
    def estimate_valid(self) -> bool:
        """Return False while the external estimate is in use and stale."""
        return self.sim.estimate_valid

    def advance_to(self, t: float) -> None:
        """Step the physics to vehicle time ``t`` (s, rounded to the 1 ms tick)."""
        n = int(round((t - self.t) * TICK_HZ))
        if n > 0:
            self.sim.step(n)

    def estimate(self) -> VehicleState:
        """Return what the controller sees."""
        return self.sim.estimate()

    def truth(self) -> VehicleState:
        """Return the true physical state."""
        return self.sim.state()

    # --- commands -----------------------------------------------------------------------------
    def set_setpoint(self, pos, vel, acc, yaw) -> None:
        """Track ``pos`` (with feedforward ``vel``/``acc`` when given) at heading ``yaw``."""
        self.sim.set_setpoint(pos, vel, acc, yaw)

    def arm(self) -> None:
        """Let the motors run."""
        self.sim.arm()

    def disarm(self) -> None:
        """Stop the motors now."""
        self.sim.disarm()

    def takeoff(self, z: float) -> None:
        """Nothing to do: the core's climb setpoints fly the takeoff."""

    def land(self) -> None:
        """Nothing to do: the core's descent setpoints fly the landing."""

    def use_external_estimate(self, on: bool) -> None:
        """Let the controllers see the external estimate (True) or the estimate model (False)."""
        self.sim.use_external_estimate(on)

    def set_external_estimate(self, pos, vel) -> None:
        """Store an external estimate (m, m/s) stamped now."""
        self.sim.set_external_estimate(pos, vel)

    # --- parameters and controllers -----------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """Return every controller's gains by firmware name, as stored."""
        return {name: self._gains[c][i] for name, (c, i) in self._where.items()}

    def parameter_meta(self, name: str) -> tuple[float, float, str, str]:
        """Return (min, max, unit, description) of gain ``name``: its stable band (`params.gain_range`)."""
        c, i = self._lookup(name)
        gain = CONTROLLERS[c].gains[i]
        lo, hi = gain_range(gain.name, gain.default)
        return lo, hi, gain.unit, f"{c} gain ({gain.source})"

    def get_param(self, name: str) -> float:
        """Return gain ``name`` as stored."""
        c, i = self._lookup(name)
        return self._gains[c][i]

    def set_param(self, name: str, value: float) -> None:
        """Store gain ``name``, and hand it to the simulator if its controller is flying."""
        c, i = self._lookup(name)
        self._gains[c][i] = value
        if c == self.sim.controller:
            self.sim.set_gain(name, value)

    def _lookup(self, name: str) -> tuple[str, int]:
        try:
            return self._where[name]
        except KeyError:
            raise InputError(f"parameter {name}: unknown to the flight stack") from None

    def switch_controller(self, name: str) -> None:
        """Fly on with controller ``name``: in flight the new one takes over the state (fresh memory, as the
        firmware's stabilizer.controller switch); disarmed, the simulator is rebuilt where the vehicle is."""
        old = self.sim
        sim = self._make_sim(name)
        if old.armed:
            sim.take_over(old)  # the physics clock is carried over: vehicle time stays continuous
        else:
            st = old.state()
            sim.reset(pos=st.pos, yaw=yaw_of_quat(*st.quat))
            self._t_offset += old.t  # vehicle time stays continuous; the new simulator's clock starts at 0
        sim.use_external_estimate(self._external)
        for i, gain in enumerate(CONTROLLERS[name].gains):
            sim.set_gain(gain.name, self._gains[name][i])
        self.sim = sim
