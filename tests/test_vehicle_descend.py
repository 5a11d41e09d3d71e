"""Land without a position estimate is PX4's Descend: the vehicle comes down whatever its last fix said.

Before: with the mocap gone (the bridge killed mid-flight), the emulator dead-reckoned from the last
ODOMETRY, whose velocity carried the bridge filter's error, and Land flew to a height target on that
drifting estimate: an estimate 0.15 m/s too fast downwards took the true vehicle up to 2.5 m and it
never landed (CI, 2026-12-23: "landing not confirmed" after 20 s). The core is driven as the vehicle
loop drives it (commander ticks every 5 ms, ODOMETRY every 10 ms until the mocap goes).
"""

from __future__ import annotations

import math

import pytest

from firmware_model.px4.commander import OffboardSetpoint
from firmware_model.px4.core import CoreConfig, VehicleCore
from firmware_model.wire.px4 import Px4Mode

pytestmark = pytest.mark.unit

HOVER = (0.0, 0.0, 1.0)


def _run(core: VehicleCore, seconds: float, sp=None, vel_error=None) -> float:
    """Advance ``seconds``; with ``vel_error`` feed fixes (the true pose, velocity off by it); return the top z."""
    end, top = core.t + seconds, -math.inf
    while core.t < end - 1e-9:
        if sp is not None:
            core.offboard_setpoint(OffboardSetpoint(t=core.t, pos=sp, vel=None, acc=None, yaw=None, yaw_rate=None))
        if vel_error is not None and round(core.t * 1000) % 10 == 0:
            s = core.stack.sim.state()
            core.stack.set_external_estimate(s.pos, tuple(v + d for v, d in zip(s.vel, vel_error)))
        core.stack.advance_to(core.t + 0.005)
        core.tick()
        top = max(top, core.stack.sim.state().pos[2])
    return top


@pytest.mark.parametrize("controller", ["pid", "mellinger", "lee"])
@pytest.mark.parametrize("vz_error", [-0.3, 0.2])
def test_landing_after_the_mocap_is_lost_descends_to_the_floor(controller, vz_error):
    error = (0.1, 0.0, vz_error)  # m/s: what the last fixes' velocity had wrong (a lagging filter's)
    core = VehicleCore(CoreConfig(external_estimate=True, controller=controller))
    core.stack.use_external_estimate(True)
    cmd = core.commander
    _run(core, 0.1, vel_error=error)
    assert cmd.arm(core.t) == 0 and cmd.takeoff(math.nan) == 0
    _run(core, 4.0, vel_error=error)
    _run(core, 0.3, HOVER, vel_error=error)
    assert cmd.set_mode(Px4Mode.OFFBOARD, core.t) == 0
    _run(core, 1.0, HOVER, vel_error=error)
    start_z = core.stack.sim.state().pos[2]
    cmd.land()  # and no fix ever again
    top = _run(core, 10.0)
    assert not core.est_valid
    assert (4, "Failsafe: no local position: Descend") in cmd.messages
    assert top < start_z + 0.15, f"climbed to {top:.2f} m while landing from {start_z:.2f} m"
    assert cmd.landed and not cmd.armed, f"still in the air at z = {core.stack.sim.state().pos[2]:.2f} m"


def test_a_landing_with_the_estimate_valid_is_not_a_descend():
    core = VehicleCore(CoreConfig())
    cmd = core.commander
    _run(core, 0.1)
    assert cmd.arm(core.t) == 0 and cmd.takeoff(math.nan) == 0
    _run(core, 4.0)
    cmd.land()
    _run(core, 6.0)
    assert cmd.landed and not cmd.armed
    assert not any("Descend" in text for _, text in cmd.messages)
