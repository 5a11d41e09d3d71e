"""A one-cell LiPo for pm.vbat and pm.state: the model has no battery otherwise.

Open-circuit voltage falls linearly with the charge used, from 4.2 V full to 3.0 V
(DEFAULT_BAT_CRITICAL_LOW_VOLTAGE, platform_defaults_cf2.h) empty; under load it sags by
``sag_v`` times the thrust fraction. The charge lasts ``hover_s`` of hovering (a Crazyflie 2.1 with
its 250 mAh cell hovers about 7 minutes, Bitcraze's product page). pm.state is lowPower (3) below
DEFAULT_BAT_LOW_VOLTAGE 3.2 V, battery (0) otherwise (pm.h PMStates).
"""

from __future__ import annotations

from dataclasses import dataclass

V_FULL, V_EMPTY, V_LOW = 4.2, 3.0, 3.2
PM_BATTERY, PM_LOW_POWER = 0, 3


@dataclass
class Battery:
    """State of charge (0..1) and the terminal voltage it gives."""

    hover_s: float = 420.0  # s of hover on a full charge
    sag_v: float = 0.35  # V at full thrust
    hover_fraction: float = 0.59  # thrust fraction at hover (1 / thrust-to-weight 1.69)
    charge: float = 1.0

    def step(self, dt: float, thrust_fraction: float) -> None:
        """Draw ``dt`` s at ``thrust_fraction`` (0..1) of full thrust."""
        self.charge = max(0.0, self.charge - dt * thrust_fraction / (self.hover_fraction * self.hover_s))

    def voltage(self, thrust_fraction: float) -> float:
        return V_EMPTY + (V_FULL - V_EMPTY) * self.charge - self.sag_v * thrust_fraction

    def state(self, thrust_fraction: float) -> int:
        return PM_LOW_POWER if self.voltage(thrust_fraction) < V_LOW else PM_BATTERY
