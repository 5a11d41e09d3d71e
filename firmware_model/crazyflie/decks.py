"""Expansion decks a profile declares (``[vehicle] decks = ["flow2"]``): their flags and their measurements.

A deck is what the firmware's deck driver makes of it, from the emulated vehicle's true state:

- ``flow2``, the Flow deck v2 (flowdeck_v1v2.c: a PMW3901 optical flow sensor, and a VL53L1x
  ranger through the zRanger2 driver, which its init starts): ``deck.bcFlow2`` and
  ``deck.bcZRanger2`` read 1, and the logs ``motion.deltaX``/``deltaY`` and ``range.zrange`` carry
  its measurements;
- ``zranger2``, the Z-ranger deck v2 (zranger2.c): ``deck.bcZRanger2`` and ``range.zrange``.

Range (zRanger2Task, every 25 ms): the distance along the body's z axis to the floor, in mm, with
the firmware's own noise model for the sensor, std = expStdA (1 + exp(expCoeff (d - expPointA))),
2.5 mm at 2.5 m and 0.2 m at 4 m; beyond 4 m the sensor reads 8190 mm, which the driver drops as an
outlier (RANGE_OUTLIER_LIMIT 5000 mm).

Flow (flowdeckTask, every 10 ms): the pixel counts the firmware's flow measurement model predicts
(mm_flow.c kalmanCoreUpdateWithFlow, Npix 35, thetapix 0.71674 rad, FLOW_RESOLUTION 0.1) from
the true body velocity, body rates and height, with flowStdFixed (2.0 counts) of noise; counts
are whole numbers, the fraction carried to the next read, and the sensor's axes are the
driver's (accpx = -deltaY, accpy = -deltaX). Below 0.1 m the height is held at 0.1 m, as the
firmware's model saturates it; the camera's lever arm (flowdeckPos) is 0, its default.

The estimate the controllers fly on stays the [estimate] model: the deck is measured and logged,
not fused, so a flight "on the Flow deck" here does not drift as a flow-only Crazyflie does.
"""

from __future__ import annotations

import math
import random

from firmware_model.crazyflie.rotation import lab_to_body
from trajectories.errors import InputError

DECKS: dict[str, tuple[str, ...]] = {"flow2": ("bcFlow2", "bcZRanger2"), "zranger2": ("bcZRanger2",)}

RANGE_PERIOD_S = 0.025  # zRanger2Task: vTaskDelayUntil 25 ms
EXP_POINT_A, EXP_STD_A, EXP_POINT_B, EXP_STD_B = 2.5, 0.0025, 4.0, 0.2  # m, zranger2.c
EXP_COEFF = math.log(EXP_STD_B / EXP_STD_A) / (EXP_POINT_B - EXP_POINT_A)
RANGE_MAX_M = 4.0  # m, expPointB: beyond it the sensor reads OUT_OF_RANGE_MM
OUT_OF_RANGE_MM = 8190
FLOW_PERIOD_S = 0.010  # flowdeckTask: vTaskDelay(10)
NPIX, THETAPIX, FLOW_RESOLUTION = 35.0, 0.71674, 0.10  # mm_flow.c
FLOW_STD = 2.0  # counts, flowStdFixed
MIN_HEIGHT_M = 0.1  # mm_flow.c saturates z_g here


def validate_decks(decks: object, where: str) -> tuple[str, ...]:
    """Return ``decks`` as a tuple of known deck names; InputError naming ``where`` otherwise."""
    if not isinstance(decks, list) or not all(isinstance(d, str) for d in decks):
        raise InputError(f"{where}: must be a list of deck names such as [\"flow2\"] (known: {', '.join(DECKS)})")
    for d in decks:
        if d not in DECKS:
            raise InputError(f"{where}: unknown deck {d!r} (known: {', '.join(DECKS)})")
    if len(set(decks)) != len(decks):
        raise InputError(f"{where}: a deck is listed twice")
    return tuple(decks)


class DeckSensors:
    """The declared decks' flags and measurements, stepped with the vehicle's true state."""

    def __init__(self, decks: tuple[str, ...] = (), seed: int = 0) -> None:
        self.decks = decks
        self.flags = {flag for d in decks for flag in DECKS[d]}
        self.has_range = "bcZRanger2" in self.flags
        self.has_flow = "bcFlow2" in self.flags
        self._rng = random.Random(seed)
        self.zrange = 0.0  # mm, range.zrange (0 with no ranger, as the firmware's ranges[] start)
        self.delta_x = 0.0  # motion.deltaX, counts in the last 10 ms
        self.delta_y = 0.0
        self._next_range = 0.0
        self._next_flow = 0.0
        self._carry = [0.0, 0.0]  # accpx, accpy fractions not yet counted

    def flag(self, name: str) -> float:
        """Return ``deck.<name>``: 1 if a declared deck sets it."""
        return 1.0 if name in self.flags else 0.0

    def step(self, t: float, pos, vel, quat, omega, ground_z: float) -> None:
        """Take the readings due at vehicle time ``t`` from the true state (lab frame, z up; body rates rad/s)."""
        if not (self.has_range or self.has_flow):
            return
        x, y = quat[1], quat[2]
        r22 = 1.0 - 2.0 * (x * x + y * y)  # cos of the tilt: the body z axis against the lab's
        height = pos[2] - ground_z
        if self.has_range and t >= self._next_range:
            self._next_range = t + RANGE_PERIOD_S
            d = height / r22 if r22 > 0.05 else math.inf
            if d > RANGE_MAX_M:
                self.zrange = OUT_OF_RANGE_MM
            else:
                std = EXP_STD_A * (1.0 + math.exp(EXP_COEFF * (d - EXP_POINT_A)))
                self.zrange = min(max(round((d + self._rng.gauss(0.0, std)) * 1000.0), 0), OUT_OF_RANGE_MM)
        if self.has_flow and t >= self._next_flow:
            self._next_flow = t + FLOW_PERIOD_S
            vbx, vby, _ = lab_to_body(quat, vel)
            h = max(height, MIN_HEIGHT_M)
            scale = FLOW_PERIOD_S * NPIX / THETAPIX / FLOW_RESOLUTION
            acc = (scale * (vbx * r22 / h - omega[1]), scale * (vby * r22 / h + omega[0]))
            counts = []
            for i in range(2):
                v = acc[i] + self._rng.gauss(0.0, FLOW_STD) + self._carry[i]
                n = float(round(v))
                self._carry[i] = v - n
                counts.append(min(max(n, -32768.0), 32767.0))
            self.delta_y, self.delta_x = -counts[0], -counts[1]  # accpx = -deltaY, accpy = -deltaX
