"""Configuration choices shared by the emulated vehicle and the host, as ``StrEnum`` registries.

Light on purpose (no numba, no pymavlink): `hil --help` derives its choices
from these. Each is validated once where it enters
(``trajectories.errors.parse_choice``); the rest of the code holds members.
"""

from __future__ import annotations

import enum


class Controller(enum.StrEnum):
    """The emulated Crazyflie's controllers (``firmware_model.crazyflie.controllers`` registers one module each)."""

    PID = "pid"  # controller_pid.c: the firmware's cascaded PID (ignores feedforward)
    MELLINGER = "mellinger"  # controller_mellinger.c: the paper's nonlinear geometric controller
    LEE = "lee"  # controller_lee.c: Lee's geometric controller


class StreamMode(enum.StrEnum):
    """How `hil fly` sends the trajectory to the vehicle."""

    SETPOINT = "setpoint"  # a low-level position (or full-state) setpoint per video frame
    GOTO = "goto"  # a high-level goTo per frame (or every Nth): the Crazyflie's planner flies between them


class MocapMode(enum.StrEnum):
    """Where the emulated vehicle's position estimate comes from."""

    INTERNAL = "internal"  # the simulator's own estimate model
    ZENOH = "zenoh"  # virtual mocap on zenoh -> bridge -> ODOMETRY over MAVLink
