"""MANUAL_CONTROL sticks flying Position mode (POSCTL), as PX4's position-mode flight task flies them.

PX4 reads MANUAL_CONTROL as a virtual RC (mavlink_receiver.cpp
``handle_message_manual_control``): x is pitch (forward), y roll (right),
r yaw (clockwise), each /1000 to [-1, 1]; z is throttle, 0..1000 mapped to
[-1, 1] (500 centred, the way MAVSDK's ``set_manual_control_input`` z of 0..1
arrives). A value outside +-1000 (INT16_MAX: "not used") reads as centred.
The sticks are live while the last message is younger than COM_RC_LOSS_T.

In Position mode (FlightTaskManualPosition, lib/mathlib Functions.hpp
``expo_deadzone``, Sticks.cpp) each stick passes a deadzone MPC_HOLD_DZ and
an expo (MPC_XY_MAN_EXPO horizontally, MPC_Z_MAN_EXPO vertically):

    deadzone(s) = (s - sign(s) dz) / (1 - dz) beyond dz, else 0
    expo(s) = (1 - e) s + e s^3

then scales to a velocity: pitch/roll by MPC_VEL_MANUAL in the heading's
frame, throttle up by MPC_Z_VEL_MAX_UP and down by MPC_Z_VEL_MAX_DN, yaw by
MPC_MAN_Y_MAX (deg/s). Sticks centred: the vehicle holds where the setpoint
stopped. Without live sticks the setpoint holds too (PX4 would also start
its RC-loss failsafe, NAV_RCL_ACT: not modelled).

The position setpoint integrates that velocity, kept within LEASH_M of the
estimate (a small vehicle cannot follow MPC_VEL_MANUAL's 10 m/s: the
setpoint would run away), and clamped FENCE_MARGIN_M inside the vehicle's
fence, so no stick moves the vehicle outside it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from firmware_model.px4.commander import VEL_CARROT_MAX_M, Estimate, Target
from firmware_model.px4.params import MAV_PARAM_TYPE_REAL32, Param
from firmware_model.wire.frames import Vec3

STICK_MAX = 1000  # MANUAL_CONTROL axis full scale
LEASH_M = VEL_CARROT_MAX_M  # m, how far the position setpoint may lead the estimate (the commander's carrot leash)
FENCE_MARGIN_M = 0.15  # m inside the fence: the vehicle's braking overshoot at its 1.1 m/s (pid) stays inside

real = MAV_PARAM_TYPE_REAL32
PARAMS = [  # PX4 defaults, units and ranges (mc_pos_control / flight_mode_manager / commander parameters)
    Param("MPC_VEL_MANUAL", real, 10.0, min=3.0, max=20.0, unit="m/s",
          description="Maximum horizontal velocity for manual controlled mode"),
    Param("MPC_Z_VEL_MAX_UP", real, 3.0, min=0.5, max=8.0, unit="m/s", description="Maximum ascent velocity"),
    Param("MPC_Z_VEL_MAX_DN", real, 1.5, min=0.5, max=4.0, unit="m/s", description="Maximum descent velocity"),
    Param("MPC_HOLD_DZ", real, 0.1, min=0.0, max=1.0, description="Deadzone for sticks in manual piloted modes"),
    Param("MPC_XY_MAN_EXPO", real, 0.6, min=0.0, max=1.0, description="Manual position control stick exponential"),
    Param("MPC_Z_MAN_EXPO", real, 0.6, min=0.0, max=1.0, description="Manual control stick vertical exponential"),
    Param("MPC_MAN_Y_MAX", real, 150.0, min=0.0, max=400.0, unit="deg/s", description="Max manual yaw rate"),
    Param("COM_RC_LOSS_T", real, 0.5, min=0.0, max=35.0, unit="s", description="Manual control loss time-out"),
]


def expo_deadzone(s: float, expo: float, deadzone: float) -> float:
    """Return stick ``s`` (-1..1) through PX4's deadzone then expo."""
    s = max(-1.0, min(1.0, s))
    if abs(s) <= deadzone:
        return 0.0
    d = (s - math.copysign(deadzone, s)) / (1.0 - deadzone) if deadzone < 1.0 else 0.0
    return (1.0 - expo) * d + expo * d * d * d


def _axis(raw: int) -> float:
    return raw / STICK_MAX if -STICK_MAX <= raw <= STICK_MAX else 0.0


@dataclass
class Sticks:
    """The last MANUAL_CONTROL, normalised as PX4 normalises it; ``t`` its vehicle time (s)."""

    pitch: float = 0.0  # -1..1, forward positive
    roll: float = 0.0  # -1..1, right positive
    throttle: float = 0.0  # -1..1, up positive (centre 0)
    yaw: float = 0.0  # -1..1, clockwise seen from above positive
    t: float = -math.inf

    def update(self, x: int, y: int, z: int, r: int, t: float) -> None:
        """Take one MANUAL_CONTROL's axes at vehicle time ``t``."""
        self.pitch, self.roll, self.yaw = _axis(x), _axis(y), _axis(r)
        self.throttle = 2.0 * _axis(z) - 1.0 if 0 <= z <= STICK_MAX else 0.0
        self.t = t

    def live(self, now: float, loss_s: float) -> bool:
        """Return True when the last sticks are younger than ``loss_s``."""
        return now - self.t <= loss_s


class PositionMode:
    """The position-mode flight task: sticks -> velocity -> a position setpoint on a leash, inside the fence."""

    lifts_off = False  # a FlightTask that never lifts the vehicle off the floor

    def __init__(self, sticks: Sticks, param: Callable[[str], float], clamp: Callable[[Vec3, float], Vec3],
                 clock: Callable[[], float], est: Estimate) -> None:
        self._sticks = sticks
        self._param = param
        self._clamp = clamp
        self._clock = clock
        self._sp = clamp(est.pos, FENCE_MARGIN_M)
        self._yaw = est.yaw

    def velocity(self) -> tuple[Vec3, float]:
        """Return the stick velocity (m/s, lab frame, heading-relative as PX4) and yaw rate (rad/s, z up) now."""
        st, p = self._sticks, self._param
        if not st.live(self._clock(), p("COM_RC_LOSS_T")):
            return (0.0, 0.0, 0.0), 0.0
        dz = p("MPC_HOLD_DZ")
        fwd = expo_deadzone(st.pitch, p("MPC_XY_MAN_EXPO"), dz)
        right = expo_deadzone(st.roll, p("MPC_XY_MAN_EXPO"), dz)
        norm = math.hypot(fwd, right)
        if norm > 1.0:  # PX4 constrains the horizontal stick vector to the unit circle
            fwd, right = fwd / norm, right / norm
        up = expo_deadzone(st.throttle, p("MPC_Z_MAN_EXPO"), dz)
        vz = up * (p("MPC_Z_VEL_MAX_UP") if up > 0 else p("MPC_Z_VEL_MAX_DN"))
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        v = p("MPC_VEL_MANUAL")
        # body forward is (cos, sin) in the z-up lab frame, body right is (sin, -cos)
        vel = ((fwd * c + right * s) * v, (fwd * s - right * c) * v, vz)
        yaw_rate = -expo_deadzone(st.yaw, 0.0, dz) * math.radians(p("MPC_MAN_Y_MAX"))
        return vel, yaw_rate

    def target(self, now: float, dt: float, est: Estimate, landed: bool) -> Target:
        """Return this tick's setpoint (``dt`` s since the last; a FlightTask, never called landed)."""
        vel, yaw_rate = self.velocity()
        self._yaw = math.atan2(math.sin(self._yaw + yaw_rate * dt), math.cos(self._yaw + yaw_rate * dt))
        sp = tuple(a + b * dt for a, b in zip(self._sp, vel, strict=True))
        lead = math.dist(sp, est.pos)
        leashed = lead > LEASH_M
        if leashed:
            k = LEASH_M / lead
            sp = tuple(e + (a - e) * k for a, e in zip(sp, est.pos, strict=True))
        clamped = self._clamp(sp, FENCE_MARGIN_M)  # type: ignore[arg-type]
        self._sp = clamped
        moving = any(vel) and not leashed and clamped == tuple(sp)  # feedforward only while the setpoint runs free
        return Target(pos=clamped, vel=vel if moving else None, yaw=self._yaw)
